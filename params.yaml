# The default profile: every stage runs for real on a 2-core CPU with no network.
render:
  metaworld:
    tasks: [button-press, drawer-open, hammer]
    demos_per_task: 10
    cameras: [corner2]
    resolution: [128, 128]
    quality: fast
    segmentation: true
    seed: 0
    max_attempts: 10
    horizon: 500
    post_success_steps: 0
    condition: id
    pool: train
    chunk_frames: 32
    shard_frames: 512

# Every encoder the pipeline runs (one encode stage each), by registered name (`manirep encoders`).
encoders:
  efficientnet_lite0:
    image_size: 96
  efficientnet_lite0_dense:
    image_size: 96    # a 6x6 grid of 112-d cells

encode:
  suite: metaworld
  batch_size: 32
  threads: 0

# The policies trained and evaluated: encoders x seeds, plus the blind baseline for each seed.
sweep:
  encoders: [efficientnet_lite0, efficientnet_lite0_dense]
  seeds: [0, 1]

train:
  suite: metaworld
  history: 4
  chunk: 10
  width: 256
  layers: 4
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
  text_model: all-MiniLM-L6-v2
  threads: 0

evaluate:
  suite: metaworld
  conditions: [id, distractors-easy, distractors-hard, textures, lighting]
  episodes_per_task: 5
  horizon: 250
  workers: 2
  videos_per_condition: 1
  seed: 0
  aggregate: true
  check_frames: 4
