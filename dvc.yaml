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

  encode:
    foreach: ${encoders}
    do:
      cmd: >-
        python stages/encode.py --encoder ${key} --demos data/demos/${encode.suite}
        --out data/features/${encode.suite}/${key}.zarr
        --metrics data/metrics/encode/${encode.suite}/${key}.json
      deps:
        - stages/encode.py
        - pipeline/cli.py
        - pipeline/config.py
        - pipeline/storage.py
        - pipeline/encoders
        - pipeline/features
        - pipeline/demos/reader.py
        - pipeline/demos/writer.py
        - data/demos/${encode.suite}
      params:
        - encoders.${key}
        - encode
      outs:
        - data/features/${encode.suite}/${key}.zarr
      metrics:
        - data/metrics/encode/${encode.suite}/${key}.json
