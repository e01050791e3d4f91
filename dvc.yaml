stages:
  render:
    matrix:
      suite: [metaworld]
    cmd: >-
      python stages/render.py --suite ${item.suite} --out data/demos/${item.suite}
      --previews data/previews/${item.suite} --metrics data/metrics/render/${item.suite}.json
    deps:
      - stages/render.py
      - pipeline/cli.py
      - pipeline/config.py
      - pipeline/storage.py
      - pipeline/seeding.py
      - pipeline/demos
      - pipeline/envs
    params:
      - render.${item.suite}
    outs:
      - data/demos/${item.suite}
      - data/previews/${item.suite}
    metrics:
      - data/metrics/render/${item.suite}.json
