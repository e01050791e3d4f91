# tiny: every stage for real, in a few minutes (the end-to-end smoke test runs this); so100 is
# swept in the slice, the second grid.
render:
  metaworld:
    tasks: [button-press]
    demos_per_task: 1
    cameras: [corner2]
    resolution: [32, 32]
    chunk_frames: 16
    shard_frames: 64
  metaworld_views:            # extra video for the slot model only (pretrain.dinosaur.views)
    suite: metaworld
    tasks: [drawer-close]
    demos_per_task: 1
    cameras: [corner, topview]
    resolution: [32, 32]
    segmentation: false
    chunk_frames: 16
    shard_frames: 64
  so100:
    tasks: [lift-cube]
    demos_per_task: 1
    cameras: [side]
    resolution: [32, 32]
    horizon: 200
    chunk_frames: 16
    shard_frames: 64
ingest: {}
encoders:
  efficientnet_lite0: {image_size: 32}
encode: {batch_size: 16}
sweep: {suites: [metaworld], encoders: [efficientnet_lite0, dinosaur], seeds: [0], act_encoders: [efficientnet_lite0],
        slice: {suites: [so100], encoders: [efficientnet_lite0], seeds: [0], act_encoders: [],
                act_suites: []}}
train:
  steps: 5
  batch_size: 8
  width: 32
  layers: 1
  heads: 2
  head_hidden: 32
  history: 2
  chunk: 4
  eval_every: 5
  checkpoint_every: 5
  val_fraction: 0.0
  act: {chunk_size: 4, n_action_steps: 2, dim_model: 32, n_heads: 2, dim_feedforward: 64, n_encoder_layers: 1, n_vae_encoder_layers: 1, latent_dim: 8}
evaluate:
  conditions: [id]
  episodes_per_task: 1
  horizon: 10
  envs: 1
  workers: 0
  videos_per_condition: 0
  check_frames: 2
pretrain:
  dinosaur:
    model: dinosaur
    suite: metaworld          # trained on this suite's demos
    views: metaworld_views    # and each camera of this store at views_weight
    image_size: 64
    n_slots: 4
    target_norm: patch
    slot_dim: 32
    feature_dim: 32
    decoder_hidden: 32
    steps: 4
    batch_size: 4
    warmup_steps: 1
    eval_frames: 8
    log_every: 2
    score_every: 2
    crop_views: 1
report: {reference: efficientnet_lite0}
