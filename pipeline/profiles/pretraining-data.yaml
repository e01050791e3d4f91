# pretraining-data: the study's ablation of VIDEOSAUR's pretraining data (its table "Pre-training
# data evaluation"): the released VIDEOSAUR (YouTube-VOS) beside VIDEOSAUR* retrained on BridgeData
# V2, Fractal, DROID and their mixture, each frozen under the same BAKU policy in MetaWorld and
# LIBERO-90 (the report's per-environment table is the study's layout). Everything else is the
# paper profile. The robot video is read as LeRobot-format datasets from data/robot_video/<name>
# (convert or download them there first; any LeRobot v3 dataset root works), and the released
# checkpoint from data/checkpoints (docs/slots.md).
# Use: manirep profile pretraining-data --out params.yaml --force && dvc repro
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
  videosaur_dinov2:          # the released VIDEOSAUR, DINOv2 ViT-B/14, trained on YouTube-VOS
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
  encoders: [videosaur_dinov2, videosaur_bridge, videosaur_fractal, videosaur_droid, videosaur_mixture]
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
# VIDEOSAUR* with the paper's pre-training settings; only the training video differs.
pretrain:
  videosaur_bridge: &videosaur
    suite: metaworld          # not read with `sources` (dvc.yaml names a suite per slot model)
    views: metaworld          # no extra video: the demos alone
    model: videosaur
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
    sources:
      - {path: data/robot_video/bridge_v2, format: lerobot, weight: 1.0}
  videosaur_fractal:
    <<: *videosaur
    sources:
      - {path: data/robot_video/fractal, format: lerobot, weight: 1.0}
  videosaur_droid:
    <<: *videosaur
    sources:
      - {path: data/robot_video/droid, format: lerobot, weight: 1.0}
  videosaur_mixture:         # D+B+F, one third each
    <<: *videosaur
    sources:
      - {path: data/robot_video/bridge_v2, format: lerobot, weight: 1.0}
      - {path: data/robot_video/fractal, format: lerobot, weight: 1.0}
      - {path: data/robot_video/droid, format: lerobot, weight: 1.0}
train:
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
# paired differences against the released VIDEOSAUR (YouTube-VOS)
report: {reference: videosaur_dinov2}
