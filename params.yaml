# The default profile: every stage runs for real on a 2-core CPU with no network.
render:
  metaworld:
    tasks: [button-press, drawer-open, hammer]
    demos_per_task: 10
    cameras: [corner2]
    resolution: [128, 128]
    quality: light            # decimated arm meshes: faster renders, same physics (docs/results.md)
    segmentation: true
    seed: 0
    max_attempts: 10
    horizon: 500
    post_success_steps: 0
    condition: id
    pool: train
    chunk_frames: 32
    shard_frames: 512
    workers: 2                # processes rendering at once (the same store for any number)
  # Extra video for slot pretraining only (pretrain.<name>.views), never encoded for a policy:
  # 12 other tasks seen from 4 other cameras, so slots cannot bind to fixed image regions.
  metaworld_views:
    suite: metaworld
    tasks: [door-open, drawer-close, window-open, button-press-topdown, push, pick-place,
            faucet-open, coffee-button, plate-slide, basketball, lever-pull, dial-turn]
    demos_per_task: 5
    cameras: [corner, corner3, corner4, topview]
    resolution: [128, 128]
    quality: light
    segmentation: false       # only the policies' own frames are scored
    seed: 1
    max_attempts: 10
    horizon: 500
    post_success_steps: 0
    condition: id
    pool: train
    chunk_frames: 32
    shard_frames: 512
    workers: 2
  libero:                     # LIBERO-90 with our scripted experts, swept in sweep.slice (docs/libero.md)
    tasks:
      - k1-put-the-black-bowl-on-the-plate
      - k7-put-the-white-bowl-on-the-plate
      - l2-pick-up-the-milk-and-put-it-in-the-basket
    demos_per_task: 10
    cameras: [agentview]
    resolution: [128, 128]
    quality: fast             # decimated scene meshes and smaller textures, same physics
    segmentation: true
    seed: 0
    max_attempts: 10
    horizon: 300
    chunk_frames: 32
    shard_frames: 512
    workers: 2
  so100:                      # the simulated SO-100 bench, swept in sweep.slice (docs/so100.md)
    tasks: [lift-cube, cube-in-bowl, cube-on-square]
    demos_per_task: 30
    cameras: [side]
    resolution: [128, 128]
    quality: light
    segmentation: true
    seed: 0
    max_attempts: 10
    horizon: 300
    chunk_frames: 32
    shard_frames: 512
    workers: 2

# Suites whose demos come from released recordings instead (`manirep ingest --help`); see the paper profile.
ingest: {}

# Every encoder the pipeline runs (one encode stage each), by registered name (`manirep encoders`).
encoders:
  efficientnet_lite0:
    image_size: 96
  efficientnet_lite0_dense:
    image_size: 96    # a 6x6 grid of 112-d cells
  # object-centric reference over the same backbone's stride-16 map (10x10 at 160 px)
  kmeans_slots:
    image_size: 160
  # oracle_slots (features pooled inside MuJoCo's ground-truth masks, the bound for slots) is left
  # out of the default run for time; add `oracle_slots: {image_size: 160}` here and in sweep.encoders.

encode:
  batch_size: 32
  threads: 0
  backend: local    # ray: episodes over `workers` Ray actors (docs/scale-out.md)
  workers: 2
  ray_address: ""   # "" uses RAY_ADDRESS, else a local cluster

# The policies trained and evaluated: suites x encoders x seeds, plus the blind baseline per suite and seed.
sweep:
  suites: [metaworld]   # one render.<suite> or ingest.<suite> section each
  encoders: [efficientnet_lite0, efficientnet_lite0_dense, kmeans_slots, videosaur]
  seeds: [0, 1, 2]    # as the study
  act_encoders: []   # encoders also trained with ACT (train.act) beside BAKU: rows <encoder>+act
  # A second, smaller grid over other suites (each suite in one grid): its own encoders (entries
  # of `encoders:`), seeds and ACT encoders; `suites: []` runs none.
  slice:    # LIBERO-90 and the simulated SO-100 bench: Lite0 under BAKU and ACT, and blind
    suites: [libero, so100]
    encoders: [efficientnet_lite0]
    seeds: [0]
    act_encoders: [efficientnet_lite0]
    act_suites: [so100]   # ACT beside BAKU on SO-100 only (the study's real-arm policy)

# Slot models pretrained on our rendered demonstrations over Lite0's stride-16 features; each is
# also an encoder of the same name (its checkpoint is data/models/slots/<name>).
pretrain:
  videosaur:
    model: videosaur
    suite: metaworld          # trained on this suite's demos
    views: metaworld_views    # and each camera of this store at views_weight (docs/slots.md)
    views_weight: 0.5
    image_size: 160
    n_slots: 8
    decoder: mlp              # DINOSAUR's MLP decoder: with SlotMixer the masks did not bind here
    featrec_weight: 1.0       # the scene is nearly static frame to frame: feature reconstruction carries the grouping
    target_norm: patch
    image_steps: 2000         # single frames first (as DINOSAUR): from scratch on clips the masks bind on some seeds only
    steps: 5000               # then 3,000 steps on clips
    clip_lr: 0.0001           # the clip phase's rate: at 4e-4 the temporal loss undoes the grouping
    sim_weight: 0.1           # the official video configs' weight: masks above k-means in 6 of 6
                              # runs (3 seeds x 2 thread counts), 4 of 6 at 1 (docs/slots.md)
    predictor_norm: true      # the slots handed to the next frame keep one scale: without it they grew ~18 a frame
    schedule_steps: 100000
    batch_size: 16            # clips of 3 frames (48 single frames in the image phase)
    lr: 0.0004
    warmup_steps: 100
    clip_len: 3
    frame_step: 2
    crop_views: 4
    crop_min_scale: 0.5
    log_every: 50
    score_every: 400
    bf16: false               # float32 on every CPU (auto: bf16 where native, faster, CPU-dependent)
    threads: 2                # 2.1x the steps/s of 1; whether it binds varies (docs/slots.md)

  # The DINOSAUR-style model is left out of the default run for time (its pretraining, 3 policies
  # and their rollouts add about 20 min on 2 cores): uncomment it and add `dinosaur` to
  # sweep.encoders.
  # dinosaur:
  #   model: dinosaur
  #   suite: metaworld          # trained on this suite's demos
  #   views: metaworld_views    # and each camera of this store at views_weight (docs/slots.md)
  #   views_weight: 1.0         # at 1, not 0.5: above k-means on 3 seeds at 1 and 2 threads (docs/slots.md)
  #   image_size: 160
  #   n_slots: 8
  #   target_norm: patch        # every patch vector at norm sqrt(D): a cosine loss, big-norm patches no longer rule
  #   steps: 6400               # the masks keep sharpening to about 5,000 steps
  #   schedule_steps: 100000   # a nearly constant rate: with decay to 0 the masks never split
  #   batch_size: 32
  #   lr: 0.0004
  #   warmup_steps: 100
  #   crop_views: 4             # random crops per episode move the scene: slots bind less by position
  #   crop_min_scale: 0.5
  #   log_every: 50
  #   score_every: 400          # held-out FG-ARI / mBO over training: data/models/slots/<name>/scores.csv
  #   bf16: false               # docs/slots.md scored it in bf16 on an AVX-512 BF16 CPU
  #   threads: 2

train:
  policy: baku      # act: LeRobot's ACT over the same tokens, with the keys under act:
  history: 2        # history ... dropout: BAKU's network
  chunk: 10
  width: 192
  layers: 3
  heads: 4
  head_hidden: 256
  dropout: 0.1
  steps: 1000
  batch_size: 32
  lr: 0.0003
  weight_decay: 0.01
  warmup_steps: 100
  val_fraction: 0.1
  eval_every: 100
  checkpoint_every: 500
  bf16: false       # true: bfloat16 autocast, dense 1.5x faster here but lower success (docs/results.md)
  text_model: all-MiniLM-L6-v2
  threads: 0
  launcher: python  # torchrun: `nproc` data-parallel processes (DDP)
  nproc: 1
  act:              # ACT at BAKU's size here, executed as BAKU is (aggregated every step); paper profile: the study's ACT
    chunk_size: 10
    n_action_steps: 1
    temporal_ensemble_coeff: 0.01
    dim_model: 192
    n_heads: 4
    dim_feedforward: 768
    feedforward_activation: relu
    n_encoder_layers: 3
    n_decoder_layers: 1
    pre_norm: false
    use_vae: true
    latent_dim: 32
    n_vae_encoder_layers: 2
    dropout: 0.1
    kl_weight: 10.0

evaluate:
  conditions: [id, distractors-easy, distractors-hard, textures, lighting]
  episodes_per_task: 3   # x 3 tasks x 3 seeds: 27 scenes per condition, each seed its own (time budget)
  horizon: 200
  envs: 12          # env slots: every task x episode of a condition at once, one encoder batch
  workers: 2
  videos_per_condition: 1
  seed: 0
  aggregate: true
  check_frames: 4
  threads: 0
  backend: local    # ray: whole waves over `workers` Ray actors (docs/scale-out.md)
  ray_address: ""
  per_suite:        # keys that differ in one suite of sweep.suites or sweep.slice.suites
    libero:         # a LIBERO step costs ~5x MetaWorld's: fewer rollouts, one condition per column
      horizon: 200    # the experts take 114 steps on average
      episodes_per_task: 2
      conditions: [id, distractors-hard, textures, lighting]
    so100: {episodes_per_task: 2}

# The report: every encoder against a reference, on paired episodes (same task, condition, seeds).
report:
  reference: efficientnet_lite0
