# paper: the protocol of Chapin et al. (2025) in MetaWorld and LIBERO-90, for machines with GPUs and
# hub access. MetaWorld: 10 tasks x 50 expert demonstrations at 224 px. LIBERO-90: its 90 tasks x
# 50 released demonstrations, ingested from the HDF5 files (download them into
# data/sources/libero_90 first: `manirep ingest libero --help`). The paper's frozen encoders; BAKU
# with 8 layers, 4 heads, history 4, chunks of 10; 3 seeds x 50 rollouts per task and condition.
# Use: manirep profile paper --out params.yaml --force && dvc repro
render:
  metaworld:
    tasks: [assembly, bin-picking, button-press, disassemble, drawer-open, hammer,
            pick-place-wall, shelf-place, stick-pull, stick-push]
    demos_per_task: 50
    cameras: [corner2]
    resolution: [224, 224]
    quality: balanced
    segmentation: true
    seed: 0
    max_attempts: 20
    horizon: 500
    post_success_steps: 0
    condition: id
    pool: train
    chunk_frames: 32
    shard_frames: 512
    workers: 2                # processes rendering at once (the same store for any number)
# LIBERO-90's released demonstrations (<task>_demo.hdf5), each recorded state re-rendered
ingest:
  libero:
    src: data/sources/libero_90
    tasks: []                 # every file: the 90 tasks
    demos_per_task: 50
    cameras: [agentview, robot0_eye_in_hand]
    resolution: [224, 224]
    quality: balanced
    segmentation: true
    check_replay: true
    chunk_frames: 32
    shard_frames: 512
encoders:
  resnet50: {dtype: bfloat16}
  r3m_resnet50: {dtype: bfloat16}
  dinov2_vitb14: {dtype: bfloat16}
  dinov2_vitb14_dense: {dtype: bfloat16}
  vc1_base: {dtype: bfloat16}
  theia_base_cdiv: {dtype: bfloat16}
  # the released DINOSAUR (COCO) and VIDEOSAUR (YT-VIS), the study's unstarred rows: fetch the
  # .ckpt files from the hub user andriizadaianchuk into data/checkpoints/ (docs/slots.md)
  dinosaur_dinov2:
    dtype: bfloat16
    extra: {checkpoint: data/checkpoints/coco_dinosaur_base14_dinov2.ckpt}
  videosaur_dinov2:         # or videosaur_dino with videosaur-ytvis.ckpt (DINO ViT-B/16, 224 px)
    dtype: bfloat16
    extra: {checkpoint: data/checkpoints/videosaur_ytvis_dinov2.ckpt}
encode:
  batch_size: 64
  threads: 0
  # On a GPU cluster (docs/scale-out.md): backend: ray, workers: <GPUs>, ray_address: <head:port>;
  # likewise evaluate.backend / evaluate.workers, and train.launcher: torchrun with train.nproc.
  backend: local
sweep:
  suites: [metaworld, libero]   # one render.<suite> or ingest.<suite> section each
  encoders: [resnet50, r3m_resnet50, dinov2_vitb14, dinov2_vitb14_dense, vc1_base, theia_base_cdiv,
             dinosaur_dinov2, dinosaur_star, videosaur_dinov2, videosaur_star]
  seeds: [0, 1, 2]
  act_encoders: []   # encoders also trained with ACT (train.act) beside BAKU: rows <encoder>+act
  # A second, smaller grid over other suites (each suite in one grid): its own encoders (entries
  # of `encoders:`), seeds and ACT encoders; `suites: []` runs none.
  slice:
    suites: []
    encoders: []
    seeds: [0]
    act_encoders: []
    act_suites: []
# DINOSAUR* and VIDEOSAUR*: slot attention over frozen DINOv2 ViT-B/14, retrained on robot video
# with the paper's settings (its table of pre-training configurations). Without `sources` they
# train on the rendered demonstrations; the paper's robot mixture is LeRobot-format datasets:
#   sources:
#     - {path: data/robot_video/bridge_v2, format: lerobot, weight: 1.0}
#     - {path: data/robot_video/fractal, format: lerobot, weight: 1.0}
#     - {path: data/robot_video/droid, format: lerobot, weight: 1.0}
# The released DINOSAUR (COCO) and VIDEOSAUR (YT-VIS) are the encoders `dinosaur_dinov2` and
# `videosaur_dinov2` above.
pretrain:
  dinosaur_star:
    model: dinosaur
    suite: metaworld          # trained on this suite's demos
    views: metaworld          # no extra video: the demos alone
    backbone: dinov2_vitb14
    backbone_final_norm: false   # DINOSAUR / VIDEOSAUR read the last block, before the final norm
    target_norm: none            # and group and reconstruct its raw features
    feature_stride: 14
    image_size: 224
    n_slots: 10
    slot_dim: 128
    iters: 3
    init: random
    straight_through: false
    decoder_hidden: 768
    decoder_layers: 3
    batch_size: 128
    lr: 0.0001
    weight_decay: 0.0
    warmup_steps: 2500
    steps: 100000
    schedule_steps: 100000
    bf16: false
    threads: 0
    log_every: 500
    score_every: 5000
  videosaur_star:
    model: videosaur
    suite: metaworld          # trained on this suite's demos
    views: metaworld          # no extra video: the demos alone
    backbone: dinov2_vitb14
    backbone_final_norm: false   # DINOSAUR / VIDEOSAUR read the last block, before the final norm
    target_norm: none            # and group and reconstruct its raw features
    feature_stride: 14
    image_size: 224
    n_slots: 10
    slot_dim: 128
    # the paper's 3 iterations, as official VIDEOSAUR runs them: 3 on an episode's first frame, 2 after
    first_iters: 3
    iters: 2
    init: random
    straight_through: false
    slot_mlp: false          # VIDEOSAUR's video configs: slot attention without the residual MLP
    # official VIDEOSAUR (ytvis_dinov2.yml): loss weights, similarity temperature, SlotMixer norms
    sim_weight: 0.1
    featrec_weight: 1.0
    sim_temperature: 0.15
    sim_threshold: 0.0
    sim_target: keys         # the similarity target from the last block's attention keys (vit_block_keys12)
    mixer_norms: true
    gru_normed_hidden: true
    renderer_hidden: 1024    # official renderer width; the allocator keeps the paper's 512
    decoder_hidden: 512
    decoder_layers: 3
    predictor_layers: 1
    predictor_hidden: 512
    predictor_heads: 4
    allocator_layers: 2
    batch_size: 128
    lr: 0.0001
    weight_decay: 0.0
    warmup_steps: 2500
    steps: 100000
    schedule_steps: 100000
    bf16: false
    threads: 0
    log_every: 500
    score_every: 5000
train:
  policy: baku      # the study's simulation policy; act: its real-robot one (the keys under act:)
  history: 4
  chunk: 10
  width: 256
  layers: 8
  heads: 4
  head_hidden: 256
  dropout: 0.1
  steps: 20000
  batch_size: 128
  lr: 0.0001
  weight_decay: 0.01
  warmup_steps: 1000
  val_fraction: 0.1
  eval_every: 1000
  checkpoint_every: 2000
  text_model: all-MiniLM-L6-v2
  threads: 0
  act:              # the study's ACT table (LeRobot's ACT): chunks of 100 run open loop
    chunk_size: 100
    n_action_steps: 100
    temporal_ensemble_coeff: null
    dim_model: 512
    n_heads: 8
    dim_feedforward: 3200
    feedforward_activation: relu
    n_encoder_layers: 4
    n_decoder_layers: 1
    pre_norm: false
    use_vae: true
    latent_dim: 32
    n_vae_encoder_layers: 4
    dropout: 0.1
    kl_weight: 10.0
evaluate:
  conditions: [id, distractors-easy, distractors-hard, textures, lighting]
  episodes_per_task: 50
  horizon: 500
  envs: 16
  workers: 8
  videos_per_condition: 2
  seed: 0
  aggregate: true
  check_frames: 4
  per_suite:
    libero: {horizon: 600}   # LIBERO's step cap; 50 rollouts from its 50 held-out start states
# paired differences against the global DINOv2 vector
report: {reference: dinov2_vitb14}
