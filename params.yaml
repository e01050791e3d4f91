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
    image_size: 128
  efficientnet_lite0_dense:
    image_size: 128

encode:
  suite: metaworld
  batch_size: 32
  threads: 0
