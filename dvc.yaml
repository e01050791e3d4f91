# Each stage's pipeline/ deps are what it imports, checked by tests/test_pipeline_smoke.py
# (tests/stage_deps.py): a module or data path a stage uses and does not list fails that test.
stages:
  render:
    foreach: ${render}   # one stage per suite section of `render:` (render@metaworld, render@libero)
    do:
      cmd: >-
        python stages/render.py --suite ${key} --out data/demos/${key}
        --previews data/previews/${key} --metrics data/metrics/render/${key}.json
      deps:
        - stages/render.py
        - pipeline/demos
        - pipeline/envs
        - pipeline/__init__.py
        - pipeline/cli.py
        - pipeline/config.py
        - pipeline/encoders/__init__.py
        - pipeline/encoders/base.py
        - pipeline/errors.py
        - pipeline/scale/__init__.py
        - pipeline/scale/ray_cluster.py
        - pipeline/integrity.py
        - pipeline/mapping.py
        - pipeline/precision.py
        - pipeline/policies/__init__.py
        - pipeline/policies/config.py
        - pipeline/registry.py
        - pipeline/seeding.py
        - pipeline/slots/__init__.py
        - pipeline/slots/config.py
        - pipeline/storage.py
      params:
        - render.${key}
      outs:
        - data/demos/${key}
        - data/previews/${key}
      metrics:
        - data/metrics/render/${key}.json

  ingest:
    foreach: ${ingest}   # one stage per section of `ingest:` (a suite under render: or ingest:, not both)
    do:
      cmd: >-
        python stages/ingest.py ${key} --out data/demos/${key}
        --previews data/previews/${key} --metrics data/metrics/ingest/${key}.json
      deps:
        - stages/ingest.py
        - pipeline/demos
        - pipeline/envs
        - pipeline/__init__.py
        - pipeline/cli.py
        - pipeline/config.py
        - pipeline/encoders/__init__.py
        - pipeline/encoders/base.py
        - pipeline/errors.py
        - pipeline/scale/__init__.py
        - pipeline/scale/ray_cluster.py
        - pipeline/integrity.py
        - pipeline/mapping.py
        - pipeline/precision.py
        - pipeline/policies/__init__.py
        - pipeline/policies/config.py
        - pipeline/registry.py
        - pipeline/seeding.py
        - pipeline/slots/__init__.py
        - pipeline/slots/config.py
        - pipeline/storage.py
        - ${item.src}
      params:
        - ingest.${key}
      outs:
        - data/demos/${key}
        - data/previews/${key}
      metrics:
        - data/metrics/ingest/${key}.json

  encode: &encode
    matrix:
      suite: ${sweep.suites}
      encoder: ${encoders}   # its keys
    cmd: >-
      python stages/encode.py --suite ${item.suite} --encoder ${item.encoder}
      --demos data/demos/${item.suite}
      --out data/features/${item.suite}/${item.encoder}.zarr
      --metrics data/metrics/encode/${item.suite}/${item.encoder}.json
    deps:
      - stages/encode.py
      - pipeline/encoders
      - pipeline/features
      - pipeline/__init__.py
      - pipeline/cli.py
      - pipeline/config.py
      - pipeline/demos/__init__.py
      - pipeline/demos/reader.py
      - pipeline/demos/schema.py
      - pipeline/demos/windows.py
      - pipeline/demos/writer.py
      - pipeline/errors.py
      - pipeline/scale/__init__.py
      - pipeline/scale/ray_cluster.py
      - pipeline/scale/ray_encode.py
      - pipeline/integrity.py
      - pipeline/mapping.py
      - pipeline/precision.py
      - pipeline/policies/__init__.py
      - pipeline/policies/config.py
      - pipeline/registry.py
      - pipeline/slots/__init__.py
      - pipeline/slots/augment.py
      - pipeline/slots/checkpoint.py
      - pipeline/slots/config.py
      - pipeline/slots/data.py
      - pipeline/slots/dinosaur.py
      - pipeline/slots/encoders.py
      - pipeline/slots/released.py
      - pipeline/slots/slot_attention.py
      - pipeline/slots/videosaur.py
      - pipeline/storage.py
      - pipeline/zoo.py
      - data/demos/${item.suite}
    params:
      - encoders.${item.encoder}
      - encode
    outs:
      - data/features/${item.suite}/${item.encoder}.zarr
    metrics:
      - data/metrics/encode/${item.suite}/${item.encoder}.json

  train: &train
    matrix:
      suite: ${sweep.suites}
      encoder: ${sweep.encoders}
      seed: ${sweep.seeds}
    cmd: >-
      python stages/train.py --suite ${item.suite} --encoder ${item.encoder} --seed ${item.seed}
      --demos data/demos/${item.suite}
      --features data/features/${item.suite}/${item.encoder}.zarr
      --out data/models/policy/${item.suite}/${item.encoder}/${item.seed}
      --metrics data/metrics/train/${item.suite}/${item.encoder}/${item.seed}.json
    deps:
      - stages/train.py
      - pipeline/features
      - pipeline/policies
      - pipeline/__init__.py
      - pipeline/cli.py
      - pipeline/config.py
      - pipeline/demos/__init__.py
      - pipeline/demos/reader.py
      - pipeline/demos/schema.py
      - pipeline/demos/windows.py
      - pipeline/encoders/__init__.py
      - pipeline/encoders/base.py
      - pipeline/encoders/safe_load.py
      - pipeline/encoders/weights.py
      - pipeline/errors.py
      - pipeline/scale/__init__.py
      - pipeline/scale/distributed.py
      - pipeline/scale/ray_cluster.py
      - pipeline/integrity.py
      - pipeline/mapping.py
      - pipeline/precision.py
      - pipeline/registry.py
      - pipeline/slots/__init__.py
      - pipeline/slots/config.py
      - pipeline/storage.py
      - data/demos/${item.suite}
      - data/features/${item.suite}/${item.encoder}.zarr
    params:
      - train
    outs:
      - data/models/policy/${item.suite}/${item.encoder}/${item.seed}/policy
    plots:
      - data/models/policy/${item.suite}/${item.encoder}/${item.seed}/log.csv:
          x: step
          y: train_loss
    metrics:
      - data/metrics/train/${item.suite}/${item.encoder}/${item.seed}.json

  train_blind: &train_blind
    matrix:
      suite: ${sweep.suites}
      seed: ${sweep.seeds}
    cmd: >-
      python stages/train.py --suite ${item.suite} --encoder blind --seed ${item.seed}
      --demos data/demos/${item.suite}
      --out data/models/policy/${item.suite}/blind/${item.seed}
      --metrics data/metrics/train/${item.suite}/blind/${item.seed}.json
    deps:
      - stages/train.py
      - pipeline/features
      - pipeline/policies
      - pipeline/__init__.py
      - pipeline/cli.py
      - pipeline/config.py
      - pipeline/demos/__init__.py
      - pipeline/demos/reader.py
      - pipeline/demos/schema.py
      - pipeline/demos/windows.py
      - pipeline/encoders/__init__.py
      - pipeline/encoders/base.py
      - pipeline/encoders/safe_load.py
      - pipeline/encoders/weights.py
      - pipeline/errors.py
      - pipeline/scale/__init__.py
      - pipeline/scale/distributed.py
      - pipeline/scale/ray_cluster.py
      - pipeline/integrity.py
      - pipeline/mapping.py
      - pipeline/precision.py
      - pipeline/registry.py
      - pipeline/slots/__init__.py
      - pipeline/slots/config.py
      - pipeline/storage.py
      - data/demos/${item.suite}
    params:
      - train
    outs:
      - data/models/policy/${item.suite}/blind/${item.seed}/policy
    plots:
      - data/models/policy/${item.suite}/blind/${item.seed}/log.csv:
          x: step
          y: train_loss
    metrics:
      - data/metrics/train/${item.suite}/blind/${item.seed}.json

  evaluate: &evaluate
    matrix:
      suite: ${sweep.suites}
      encoder: ${sweep.encoders}
      seed: ${sweep.seeds}
    cmd: >-
      python stages/evaluate.py --suite ${item.suite} --encoder ${item.encoder} --seed ${item.seed}
      --demos data/demos/${item.suite}
      --out data/eval/${item.suite}/${item.encoder}/${item.seed}
      --metrics data/metrics/eval/${item.suite}/${item.encoder}/${item.seed}.json
    deps:
      - stages/evaluate.py
      - pipeline/encoders
      - pipeline/envs
      - pipeline/eval
      - pipeline/features
      - pipeline/policies
      - pipeline/__init__.py
      - pipeline/cli.py
      - pipeline/config.py
      - pipeline/demos/__init__.py
      - pipeline/demos/reader.py
      - pipeline/demos/schema.py
      - pipeline/demos/windows.py
      - pipeline/errors.py
      - pipeline/scale/__init__.py
      - pipeline/scale/distributed.py
      - pipeline/scale/ray_cluster.py
      - pipeline/scale/ray_rollouts.py
      - pipeline/integrity.py
      - pipeline/mapping.py
      - pipeline/precision.py
      - pipeline/registry.py
      - pipeline/seeding.py
      - pipeline/slots/__init__.py
      - pipeline/slots/augment.py
      - pipeline/slots/checkpoint.py
      - pipeline/slots/config.py
      - pipeline/slots/data.py
      - pipeline/slots/dinosaur.py
      - pipeline/slots/encoders.py
      - pipeline/slots/released.py
      - pipeline/slots/slot_attention.py
      - pipeline/slots/videosaur.py
      - pipeline/storage.py
      - pipeline/zoo.py
      - data/demos/${item.suite}
      - data/features/${item.suite}/${item.encoder}.zarr
      - data/models/policy/${item.suite}/${item.encoder}/${item.seed}/policy
    params:
      - evaluate
    outs:
      - data/eval/${item.suite}/${item.encoder}/${item.seed}
    metrics:
      - data/metrics/eval/${item.suite}/${item.encoder}/${item.seed}.json

  evaluate_blind: &evaluate_blind
    matrix:
      suite: ${sweep.suites}
      seed: ${sweep.seeds}
    cmd: >-
      python stages/evaluate.py --suite ${item.suite} --encoder blind --seed ${item.seed}
      --demos data/demos/${item.suite}
      --out data/eval/${item.suite}/blind/${item.seed}
      --metrics data/metrics/eval/${item.suite}/blind/${item.seed}.json
    deps:
      - stages/evaluate.py
      - pipeline/encoders
      - pipeline/envs
      - pipeline/eval
      - pipeline/features
      - pipeline/policies
      - pipeline/__init__.py
      - pipeline/cli.py
      - pipeline/config.py
      - pipeline/demos/__init__.py
      - pipeline/demos/reader.py
      - pipeline/demos/schema.py
      - pipeline/demos/windows.py
      - pipeline/errors.py
      - pipeline/scale/__init__.py
      - pipeline/scale/distributed.py
      - pipeline/scale/ray_cluster.py
      - pipeline/scale/ray_rollouts.py
      - pipeline/integrity.py
      - pipeline/mapping.py
      - pipeline/precision.py
      - pipeline/registry.py
      - pipeline/seeding.py
      - pipeline/slots/__init__.py
      - pipeline/slots/augment.py
      - pipeline/slots/checkpoint.py
      - pipeline/slots/config.py
      - pipeline/slots/data.py
      - pipeline/slots/dinosaur.py
      - pipeline/slots/encoders.py
      - pipeline/slots/released.py
      - pipeline/slots/slot_attention.py
      - pipeline/slots/videosaur.py
      - pipeline/storage.py
      - pipeline/zoo.py
      - data/demos/${item.suite}
      - data/models/policy/${item.suite}/blind/${item.seed}/policy
    params:
      - evaluate
    outs:
      - data/eval/${item.suite}/blind/${item.seed}
    metrics:
      - data/metrics/eval/${item.suite}/blind/${item.seed}.json

  train_act: &train_act   # LeRobot's ACT beside BAKU for sweep.act_encoders: the report's rows <encoder>+act
    matrix:
      suite: ${sweep.suites}
      encoder: ${sweep.act_encoders}
      seed: ${sweep.seeds}
    cmd: >-
      python stages/train.py --policy-type act --suite ${item.suite} --encoder ${item.encoder} --seed ${item.seed}
      --demos data/demos/${item.suite}
      --features data/features/${item.suite}/${item.encoder}.zarr
      --out data/models/policy/${item.suite}/${item.encoder}+act/${item.seed}
      --metrics data/metrics/train/${item.suite}/${item.encoder}+act/${item.seed}.json
    deps:
      - stages/train.py
      - pipeline/features
      - pipeline/policies
      - pipeline/__init__.py
      - pipeline/cli.py
      - pipeline/config.py
      - pipeline/demos/__init__.py
      - pipeline/demos/reader.py
      - pipeline/demos/schema.py
      - pipeline/demos/windows.py
      - pipeline/encoders/__init__.py
      - pipeline/encoders/base.py
      - pipeline/encoders/safe_load.py
      - pipeline/encoders/weights.py
      - pipeline/errors.py
      - pipeline/scale/__init__.py
      - pipeline/scale/distributed.py
      - pipeline/scale/ray_cluster.py
      - pipeline/integrity.py
      - pipeline/mapping.py
      - pipeline/precision.py
      - pipeline/registry.py
      - pipeline/slots/__init__.py
      - pipeline/slots/config.py
      - pipeline/storage.py
      - data/demos/${item.suite}
      - data/features/${item.suite}/${item.encoder}.zarr
    params:
      - train
    outs:
      - data/models/policy/${item.suite}/${item.encoder}+act/${item.seed}/policy
    plots:
      - data/models/policy/${item.suite}/${item.encoder}+act/${item.seed}/log.csv:
          x: step
          y: train_loss
    metrics:
      - data/metrics/train/${item.suite}/${item.encoder}+act/${item.seed}.json

  evaluate_act: &evaluate_act   # LeRobot's ACT beside BAKU for sweep.act_encoders: the report's rows <encoder>+act
    matrix:
      suite: ${sweep.suites}
      encoder: ${sweep.act_encoders}
      seed: ${sweep.seeds}
    cmd: >-
      python stages/evaluate.py --policy-type act --suite ${item.suite} --encoder ${item.encoder} --seed ${item.seed}
      --demos data/demos/${item.suite}
      --out data/eval/${item.suite}/${item.encoder}+act/${item.seed}
      --metrics data/metrics/eval/${item.suite}/${item.encoder}+act/${item.seed}.json
    deps:
      - stages/evaluate.py
      - pipeline/encoders
      - pipeline/envs
      - pipeline/eval
      - pipeline/features
      - pipeline/policies
      - pipeline/__init__.py
      - pipeline/cli.py
      - pipeline/config.py
      - pipeline/demos/__init__.py
      - pipeline/demos/reader.py
      - pipeline/demos/schema.py
      - pipeline/demos/windows.py
      - pipeline/errors.py
      - pipeline/scale/__init__.py
      - pipeline/scale/distributed.py
      - pipeline/scale/ray_cluster.py
      - pipeline/scale/ray_rollouts.py
      - pipeline/integrity.py
      - pipeline/mapping.py
      - pipeline/precision.py
      - pipeline/registry.py
      - pipeline/seeding.py
      - pipeline/slots/__init__.py
      - pipeline/slots/augment.py
      - pipeline/slots/checkpoint.py
      - pipeline/slots/config.py
      - pipeline/slots/data.py
      - pipeline/slots/dinosaur.py
      - pipeline/slots/encoders.py
      - pipeline/slots/released.py
      - pipeline/slots/slot_attention.py
      - pipeline/slots/videosaur.py
      - pipeline/storage.py
      - pipeline/zoo.py
      - data/demos/${item.suite}
      - data/features/${item.suite}/${item.encoder}.zarr
      - data/models/policy/${item.suite}/${item.encoder}+act/${item.seed}/policy
    params:
      - evaluate
    outs:
      - data/eval/${item.suite}/${item.encoder}+act/${item.seed}
    metrics:
      - data/metrics/eval/${item.suite}/${item.encoder}+act/${item.seed}.json

  report:
    cmd: >-
      python stages/report.py --evals data/eval --out data/report
      --metrics data/metrics/report.json
    deps:
      - stages/report.py
      - pipeline/envs
      - pipeline/report
      - pipeline/eval/__init__.py
      - pipeline/eval/bootstrap.py
      - pipeline/eval/columns.py
      - pipeline/__init__.py
      - pipeline/cli.py
      - pipeline/config.py
      - pipeline/encoders/__init__.py
      - pipeline/encoders/base.py
      - pipeline/errors.py
      - pipeline/scale/__init__.py
      - pipeline/scale/ray_cluster.py
      - pipeline/mapping.py
      - pipeline/precision.py
      - pipeline/policies/__init__.py
      - pipeline/policies/config.py
      - pipeline/registry.py
      - pipeline/seeding.py
      - pipeline/slots/__init__.py
      - pipeline/slots/config.py
      - data/eval
      - data/models             # the slot models' mask galleries (data/models/slots: none without pretrain:)
    params:
      - evaluate        # its conditions, per suite
      - sweep.suites
      - sweep.slice.suites
      - render
      - ingest
      - report
    outs:
      - data/report
    metrics:
      - data/metrics/report.json

  plots_template:
    cmd: python stages/plots_template.py --out data/plots/template.html
    deps:
      - stages/plots_template.py
      - pipeline/__init__.py
      - pipeline/cli.py
      - pipeline/errors.py
      - pipeline/scale/__init__.py
      - pipeline/scale/ray_cluster.py
      - pipeline/report/__init__.py
      - pipeline/report/plots_template.py
      - pipeline/storage.py
    outs:
      - data/plots/template.html

  pretrain:
    foreach: ${pretrain}   # each section names `suite` and `views` (the suite: no extra video)
    do:
      cmd: >-
        python stages/pretrain.py --name ${key} --demos data/demos/${item.suite}
        --views data/demos/${item.views}
        --out data/models/slots/${key} --metrics data/metrics/pretrain/${key}.json
        --cache data/cache/slots
      deps:
        - stages/pretrain.py
        - pipeline/encoders
        - pipeline/slots
        - pipeline/__init__.py
        - pipeline/cli.py
        - pipeline/config.py
        - pipeline/demos/__init__.py
        - pipeline/demos/reader.py
        - pipeline/demos/schema.py
        - pipeline/demos/windows.py
        - pipeline/errors.py
        - pipeline/scale/__init__.py
        - pipeline/scale/distributed.py
        - pipeline/scale/ray_cluster.py
        - pipeline/integrity.py
        - pipeline/mapping.py
        - pipeline/precision.py
        - pipeline/policies/__init__.py
        - pipeline/policies/config.py
        - pipeline/registry.py
        - pipeline/storage.py
        - data/demos/${item.suite}
        - data/demos/${item.views}   # extra video (`views`); the suite's store again when none
      params:
        - pretrain.${key}
      outs:
        - data/models/slots/${key}
      metrics:
        - data/metrics/pretrain/${key}.json

  encode_slots:
    matrix:
      suite: ${sweep.suites}
      model: ${pretrain}   # its keys
    cmd: >-
      python stages/encode.py --suite ${item.suite} --encoder ${item.model}
      --demos data/demos/${item.suite}
      --out data/features/${item.suite}/${item.model}.zarr
      --metrics data/metrics/encode/${item.suite}/${item.model}.json
    deps:
      - stages/encode.py
      - pipeline/encoders
      - pipeline/features
      - pipeline/__init__.py
      - pipeline/cli.py
      - pipeline/config.py
      - pipeline/demos/__init__.py
      - pipeline/demos/reader.py
      - pipeline/demos/schema.py
      - pipeline/demos/windows.py
      - pipeline/demos/writer.py
      - pipeline/errors.py
      - pipeline/scale/__init__.py
      - pipeline/scale/ray_cluster.py
      - pipeline/scale/ray_encode.py
      - pipeline/integrity.py
      - pipeline/mapping.py
      - pipeline/precision.py
      - pipeline/policies/__init__.py
      - pipeline/policies/config.py
      - pipeline/registry.py
      - pipeline/slots/__init__.py
      - pipeline/slots/augment.py
      - pipeline/slots/checkpoint.py
      - pipeline/slots/config.py
      - pipeline/slots/data.py
      - pipeline/slots/dinosaur.py
      - pipeline/slots/encoders.py
      - pipeline/slots/released.py
      - pipeline/slots/slot_attention.py
      - pipeline/slots/videosaur.py
      - pipeline/storage.py
      - pipeline/zoo.py
      - data/demos/${item.suite}
      - data/models/slots/${item.model}
    params:
      - encode
    outs:
      - data/features/${item.suite}/${item.model}.zarr
    metrics:
      - data/metrics/encode/${item.suite}/${item.model}.json

  # The slice (sweep.slice): the same stages over a smaller grid of other suites, with its own
  # encoders and seeds (DVC's matrix cannot leave combinations out of one grid).
  encode_slice:
    <<: *encode
    matrix:
      suite: ${sweep.slice.suites}
      encoder: ${sweep.slice.encoders}
  train_slice:
    <<: *train
    matrix:
      suite: ${sweep.slice.suites}
      encoder: ${sweep.slice.encoders}
      seed: ${sweep.slice.seeds}
  train_blind_slice:
    <<: *train_blind
    matrix:
      suite: ${sweep.slice.suites}
      seed: ${sweep.slice.seeds}
  evaluate_slice:
    <<: *evaluate
    matrix:
      suite: ${sweep.slice.suites}
      encoder: ${sweep.slice.encoders}
      seed: ${sweep.slice.seeds}
  evaluate_blind_slice:
    <<: *evaluate_blind
    matrix:
      suite: ${sweep.slice.suites}
      seed: ${sweep.slice.seeds}
  train_act_slice:
    <<: *train_act
    matrix:
      suite: ${sweep.slice.act_suites}
      encoder: ${sweep.slice.act_encoders}
      seed: ${sweep.slice.seeds}
  evaluate_act_slice:
    <<: *evaluate_act
    matrix:
      suite: ${sweep.slice.act_suites}
      encoder: ${sweep.slice.act_encoders}
      seed: ${sweep.slice.seeds}

plots:
  - slot-pretraining-loss:
      x: step
      y:
        data/models/slots/dinosaur/loss.csv: loss
        data/models/slots/videosaur/loss.csv: loss
  - slot-pretraining-fg-ari:
      x: step
      y:
        data/models/slots/dinosaur/scores.csv: fg_ari
        data/models/slots/videosaur/scores.csv: fg_ari
