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

  encode:
    foreach: ${encoders}
    do:
      cmd: >-
        python stages/encode.py --encoder ${key} --demos data/demos/${encode.suite}
        --out data/features/${encode.suite}/${key}.zarr
        --metrics data/metrics/encode/${encode.suite}/${key}.json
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
        - data/demos/${encode.suite}
      params:
        - encoders.${key}
        - encode
      outs:
        - data/features/${encode.suite}/${key}.zarr
      metrics:
        - data/metrics/encode/${encode.suite}/${key}.json

  train:
    matrix:
      encoder: ${sweep.encoders}
      seed: ${sweep.seeds}
    cmd: >-
      python stages/train.py --encoder ${item.encoder} --seed ${item.seed}
      --demos data/demos/${train.suite}
      --features data/features/${train.suite}/${item.encoder}.zarr
      --out data/models/policy/${train.suite}/${item.encoder}/${item.seed}
      --metrics data/metrics/train/${train.suite}/${item.encoder}/${item.seed}.json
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
      - pipeline/registry.py
      - pipeline/slots/__init__.py
      - pipeline/slots/config.py
      - pipeline/storage.py
      - data/demos/${train.suite}
      - data/features/${train.suite}/${item.encoder}.zarr
    params:
      - train
    outs:
      - data/models/policy/${train.suite}/${item.encoder}/${item.seed}/policy
    plots:
      - data/models/policy/${train.suite}/${item.encoder}/${item.seed}/log.csv:
          x: step
          y: train_loss
    metrics:
      - data/metrics/train/${train.suite}/${item.encoder}/${item.seed}.json

  train_blind:
    matrix:
      seed: ${sweep.seeds}
    cmd: >-
      python stages/train.py --encoder blind --seed ${item.seed}
      --demos data/demos/${train.suite}
      --out data/models/policy/${train.suite}/blind/${item.seed}
      --metrics data/metrics/train/${train.suite}/blind/${item.seed}.json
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
      - pipeline/registry.py
      - pipeline/slots/__init__.py
      - pipeline/slots/config.py
      - pipeline/storage.py
      - data/demos/${train.suite}
    params:
      - train
    outs:
      - data/models/policy/${train.suite}/blind/${item.seed}/policy
    plots:
      - data/models/policy/${train.suite}/blind/${item.seed}/log.csv:
          x: step
          y: train_loss
    metrics:
      - data/metrics/train/${train.suite}/blind/${item.seed}.json

  evaluate:
    matrix:
      encoder: ${sweep.encoders}
      seed: ${sweep.seeds}
    cmd: >-
      python stages/evaluate.py --encoder ${item.encoder} --seed ${item.seed}
      --demos data/demos/${evaluate.suite}
      --out data/eval/${evaluate.suite}/${item.encoder}/${item.seed}
      --metrics data/metrics/eval/${evaluate.suite}/${item.encoder}/${item.seed}.json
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
      - data/demos/${evaluate.suite}
      - data/features/${evaluate.suite}/${item.encoder}.zarr
      - data/models/policy/${evaluate.suite}/${item.encoder}/${item.seed}/policy
    params:
      - evaluate
    outs:
      - data/eval/${evaluate.suite}/${item.encoder}/${item.seed}
    metrics:
      - data/metrics/eval/${evaluate.suite}/${item.encoder}/${item.seed}.json

  evaluate_blind:
    matrix:
      seed: ${sweep.seeds}
    cmd: >-
      python stages/evaluate.py --encoder blind --seed ${item.seed}
      --demos data/demos/${evaluate.suite}
      --out data/eval/${evaluate.suite}/blind/${item.seed}
      --metrics data/metrics/eval/${evaluate.suite}/blind/${item.seed}.json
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
      - data/demos/${evaluate.suite}
      - data/models/policy/${evaluate.suite}/blind/${item.seed}/policy
    params:
      - evaluate
    outs:
      - data/eval/${evaluate.suite}/blind/${item.seed}
    metrics:
      - data/metrics/eval/${evaluate.suite}/blind/${item.seed}.json

  report:
    cmd: >-
      python stages/report.py --evals data/eval/${evaluate.suite} --out data/report
      --metrics data/metrics/report.json
    deps:
      - stages/report.py
      - pipeline/envs
      - pipeline/report
      - pipeline/__init__.py
      - pipeline/cli.py
      - pipeline/config.py
      - pipeline/encoders/__init__.py
      - pipeline/encoders/base.py
      - pipeline/errors.py
      - pipeline/scale/__init__.py
      - pipeline/scale/ray_cluster.py
      - pipeline/mapping.py
      - pipeline/policies/__init__.py
      - pipeline/policies/config.py
      - pipeline/registry.py
      - pipeline/seeding.py
      - pipeline/slots/__init__.py
      - pipeline/slots/config.py
      - data/eval/${evaluate.suite}
      - data/models/slots       # the slot models' mask galleries
    params:
      - evaluate.conditions
      - render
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
    foreach: ${pretrain}
    do:
      cmd: >-
        python stages/pretrain.py --name ${key} --demos data/demos/${encode.suite}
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
        - pipeline/policies/__init__.py
        - pipeline/policies/config.py
        - pipeline/registry.py
        - pipeline/storage.py
        - data/demos/${encode.suite}
      params:
        - pretrain.${key}
      outs:
        - data/models/slots/${key}
      metrics:
        - data/metrics/pretrain/${key}.json

  encode_slots:
    foreach: ${pretrain}
    do:
      cmd: >-
        python stages/encode.py --encoder ${key} --demos data/demos/${encode.suite}
        --out data/features/${encode.suite}/${key}.zarr
        --metrics data/metrics/encode/${encode.suite}/${key}.json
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
        - data/demos/${encode.suite}
        - data/models/slots/${key}
      params:
        - encode
      outs:
        - data/features/${encode.suite}/${key}.zarr
      metrics:
        - data/metrics/encode/${encode.suite}/${key}.json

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
