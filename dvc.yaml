# The paper pipeline: raw data -> prepared inputs -> training matrix -> evaluation -> reports.
# Every stage is one CLI command; every parameter it reads is declared under `params`, and every file of
# psvdata/psvnet its command imports under `deps` (a folder covers its files; tests/test_dvc_deps.py
# derives the imports and fails on a missing one, naming it).
# Demo profile in params.yaml (synthetic data); the paper profile is params-paper.yaml (README).
stages:
  synth:
    foreach: [kitti, cityscapes, orfd, indoor]
    do:
      cmd: psvdata synth ${item} --out data/raw/${item} --truth data/truth/${item} --quiet
      deps:
        - psvdata/__init__.py
        - psvdata/cli/__init__.py
        - psvdata/cli/common.py
        - psvdata/cli/synth.py
        - psvdata/config.py
        - psvdata/errors.py
        - psvdata/io.py
        - psvdata/labels.py
        - psvdata/lazycli.py
        - psvdata/readers
        - psvdata/synth
      params:
        - synth.${item}
      outs:
        - data/raw/${item}
        - data/truth/${item}

  convert:
    foreach: ${raw}             # dataset -> raw root (params.yaml `raw`: the synthetic trees in the demo)
    do:
      cmd: psvdata convert ${key} --root ${item} --out data/prepared/${key} --quiet
      deps:                   # the code it imports: psvdata/convert and what that imports, the CLI
        - ${item}
        - psvdata/__init__.py   # __version__: part of each frame's fingerprint
        - psvdata/cli/__init__.py
        - psvdata/cli/common.py
        - psvdata/cli/convert.py
        - psvdata/config.py
        - psvdata/convert/__init__.py
        - psvdata/convert/frame.py
        - psvdata/convert/registry.py
        - psvdata/convert/runner.py
        - psvdata/convert/shards.py
        - psvdata/convert/workers.py
        - psvdata/convert/${key}.py
        - psvdata/errors.py
        - psvdata/geometry
        - psvdata/io.py
        - psvdata/labels.py
        - psvdata/layout.py
        - psvdata/lazycli.py
        - psvdata/memory.py
        - psvdata/readers/__init__.py
        - psvdata/readers/base.py
        - psvdata/readers/${key}.py
      params:
        - convert.${key}
      outs:
        - data/prepared/${key}

  prior:
    foreach: [kitti, cityscapes]
    do:
      cmd: psvdata prior --dataset ${item} --prepared data/prepared/${item} --out data/priors/${item}.npy
      deps:
        - data/prepared/${item}
        - psvdata/__init__.py
        - psvdata/cli/__init__.py
        - psvdata/cli/common.py
        - psvdata/cli/prior.py
        - psvdata/config.py
        - psvdata/errors.py
        - psvdata/io.py
        - psvdata/labels.py
        - psvdata/layout.py
        - psvdata/lazycli.py
        - psvdata/prior.py
        - psvdata/readers
      params:
        - prior.${item}
      outs:
        - data/priors/${item}.npy
        - data/priors/${item}.png
        - data/priors/${item}.json

  prior-indoor:
    cmd: psvdata prior --dataset indoor --prepared data/prepared/indoor --parametric --out data/priors/indoor.npy
    deps:
      - data/prepared/indoor
      - psvdata/__init__.py
      - psvdata/cli/__init__.py
      - psvdata/cli/common.py
      - psvdata/cli/prior.py
      - psvdata/config.py
      - psvdata/errors.py
      - psvdata/io.py
      - psvdata/labels.py
      - psvdata/layout.py
      - psvdata/lazycli.py
      - psvdata/prior.py
      - psvdata/readers
    params:
      - prior.indoor
    outs:
      - data/priors/indoor.npy
      - data/priors/indoor.png
      - data/priors/indoor.json

  train:
    matrix:
      dataset: [kitti, cityscapes]
      method: [psv, sne, "off"]
      labels: [0, 1, 30, 100]
    cmd: psvnet train --dataset ${item.dataset} --method ${item.method} --labels ${item.labels}%
    deps:
      - data/prepared/${item.dataset}
      - data/priors/${item.dataset}.npy
      - psvdata/__init__.py
      - psvdata/cli/__init__.py
      - psvdata/cli/common.py
      - psvdata/config.py
      - psvdata/errors.py
      - psvdata/io.py
      - psvdata/labels.py
      - psvdata/layout.py
      - psvdata/lazycli.py
      - psvdata/prior.py
      - psvnet/__init__.py
      - psvnet/checkpoint.py
      - psvnet/cli/train.py
      - psvnet/data.py
      - psvnet/losses.py
      - psvnet/methods/__init__.py
      - psvnet/methods/base.py
      - psvnet/methods/pixelwise.py
      - psvnet/methods/${item.method}.py
      - psvnet/metrics.py
      - psvnet/normal_cues.py
      - psvnet/models/__init__.py
      - psvnet/models/weights.py
      - psvnet/models/${item.method}
      - psvnet/render.py
      - psvnet/resample.py
      - psvnet/train.py
      - psvnet/train_config.py
      - psvnet/train_monitor.py
    params:
      - train.common
      - train.${item.method}
      - datasets.${item.dataset}
    outs:
      - runs/${item.dataset}/${item.method}/labels_${item.labels}

  train-ours:                 # "PSV-Net, ours" (method psvx): train.psv plus the scene departures of train.psvx
    matrix:
      dataset: [kitti, cityscapes]
      labels: [0, 1, 30, 100]
    cmd: psvnet train --dataset ${item.dataset} --method psvx --labels ${item.labels}%
    deps:
      - data/prepared/${item.dataset}
      - data/priors/${item.dataset}.npy
      - psvdata/__init__.py
      - psvdata/cli/__init__.py
      - psvdata/cli/common.py
      - psvdata/config.py
      - psvdata/errors.py
      - psvdata/io.py
      - psvdata/labels.py
      - psvdata/layout.py
      - psvdata/lazycli.py
      - psvdata/prior.py
      - psvnet/__init__.py
      - psvnet/checkpoint.py
      - psvnet/cli/train.py
      - psvnet/data.py
      - psvnet/losses.py
      - psvnet/methods/__init__.py
      - psvnet/methods/base.py
      - psvnet/methods/psv.py
      - psvnet/metrics.py
      - psvnet/normal_cues.py
      - psvnet/models/__init__.py
      - psvnet/models/psv
      - psvnet/render.py
      - psvnet/resample.py
      - psvnet/train.py
      - psvnet/train_config.py
      - psvnet/train_monitor.py
    params:
      - train.common
      - train.psv
      - train.psvx
      - datasets.${item.dataset}
    outs:
      - runs/${item.dataset}/psvx/labels_${item.labels}

  train-indoor:
    cmd: psvnet train --dataset indoor --method psv --labels 0%
    deps:
      - data/prepared/indoor
      - data/priors/indoor.npy
      - psvdata/__init__.py
      - psvdata/cli/__init__.py
      - psvdata/cli/common.py
      - psvdata/config.py
      - psvdata/errors.py
      - psvdata/io.py
      - psvdata/labels.py
      - psvdata/layout.py
      - psvdata/lazycli.py
      - psvdata/prior.py
      - psvnet/__init__.py
      - psvnet/checkpoint.py
      - psvnet/cli/train.py
      - psvnet/data.py
      - psvnet/losses.py
      - psvnet/methods/__init__.py
      - psvnet/methods/base.py
      - psvnet/methods/psv.py
      - psvnet/metrics.py
      - psvnet/normal_cues.py
      - psvnet/models/__init__.py
      - psvnet/models/psv
      - psvnet/render.py
      - psvnet/resample.py
      - psvnet/train.py
      - psvnet/train_config.py
      - psvnet/train_monitor.py
    params:
      - train.common
      - train.psv
      - datasets.indoor
    outs:
      - runs/indoor/psv/labels_0

  evaluate:
    matrix:
      dataset: [kitti, cityscapes]
      method: [psv, sne, "off"]
      labels: [0, 1, 30, 100]
    cmd: >-
      psvnet evaluate --checkpoint runs/${item.dataset}/${item.method}/labels_${item.labels}/model.pt
      --prepared data/prepared/${item.dataset} --dataset ${item.dataset}
      --out evals/${item.dataset}/${item.method}/labels_${item.labels}/metrics.json
    deps:
      - runs/${item.dataset}/${item.method}/labels_${item.labels}
      - data/prepared/${item.dataset}
      - psvdata/__init__.py
      - psvdata/cli/__init__.py
      - psvdata/cli/common.py
      - psvdata/config.py
      - psvdata/errors.py
      - psvdata/geometry
      - psvdata/io.py
      - psvdata/labels.py
      - psvdata/layout.py
      - psvdata/lazycli.py
      - psvdata/readers
      - psvnet/__init__.py
      - psvnet/checkpoint.py
      - psvnet/cli/evaluate.py
      - psvnet/data.py
      - psvnet/diagnose.py
      - psvnet/evaluate.py
      - psvnet/export
      - psvnet/losses.py
      - psvnet/methods/__init__.py
      - psvnet/methods/base.py
      - psvnet/methods/pixelwise.py
      - psvnet/methods/${item.method}.py
      - psvnet/metrics.py
      - psvnet/normal_cues.py
      - psvnet/models/__init__.py
      - psvnet/models/weights.py
      - psvnet/models/${item.method}
      - psvnet/predict.py
      - psvnet/render.py
      - psvnet/resample.py
    params:
      - evaluate
    metrics:
      - evals/${item.dataset}/${item.method}/labels_${item.labels}/metrics.json:
          cache: false
    plots:
      - evals/${item.dataset}/${item.method}/labels_${item.labels}/metrics_history.csv:
          cache: false
          x: step
          y: val_iou
    outs:
      - evals/${item.dataset}/${item.method}/labels_${item.labels}/metrics_per_image.csv
      - evals/${item.dataset}/${item.method}/labels_${item.labels}/metrics_pr.csv
      - evals/${item.dataset}/${item.method}/labels_${item.labels}/metrics_examples

  evaluate-ours:          # "PSV-Net, ours" (psvx): its networks are PSV-Net's
    matrix:
      dataset: [kitti, cityscapes]
      labels: [0, 1, 30, 100]
    cmd: >-
      psvnet evaluate --checkpoint runs/${item.dataset}/psvx/labels_${item.labels}/model.pt
      --prepared data/prepared/${item.dataset} --dataset ${item.dataset}
      --out evals/${item.dataset}/psvx/labels_${item.labels}/metrics.json
    deps:
      - runs/${item.dataset}/psvx/labels_${item.labels}
      - data/prepared/${item.dataset}
      - psvdata/__init__.py
      - psvdata/cli/__init__.py
      - psvdata/cli/common.py
      - psvdata/config.py
      - psvdata/errors.py
      - psvdata/geometry
      - psvdata/io.py
      - psvdata/labels.py
      - psvdata/layout.py
      - psvdata/lazycli.py
      - psvdata/readers
      - psvnet/__init__.py
      - psvnet/checkpoint.py
      - psvnet/cli/evaluate.py
      - psvnet/data.py
      - psvnet/diagnose.py
      - psvnet/evaluate.py
      - psvnet/export
      - psvnet/losses.py
      - psvnet/methods/__init__.py
      - psvnet/methods/base.py
      - psvnet/methods/psv.py
      - psvnet/metrics.py
      - psvnet/normal_cues.py
      - psvnet/models/__init__.py
      - psvnet/models/psv
      - psvnet/predict.py
      - psvnet/render.py
      - psvnet/resample.py
    params:
      - evaluate
    metrics:
      - evals/${item.dataset}/psvx/labels_${item.labels}/metrics.json:
          cache: false
    plots:
      - evals/${item.dataset}/psvx/labels_${item.labels}/metrics_history.csv:
          cache: false
          x: step
          y: val_iou
    outs:
      - evals/${item.dataset}/psvx/labels_${item.labels}/metrics_per_image.csv
      - evals/${item.dataset}/psvx/labels_${item.labels}/metrics_pr.csv
      - evals/${item.dataset}/psvx/labels_${item.labels}/metrics_examples

  cross-evaluate:
    matrix:
      method: [psv, sne, "off"]
      labels: [0, 1, 30, 100]
    cmd: >-
      psvnet evaluate --checkpoint runs/kitti/${item.method}/labels_${item.labels}/model.pt
      --prepared data/prepared/orfd --dataset orfd --fit bottom_crop
      --out evals/kitti_to_orfd/${item.method}/labels_${item.labels}/metrics.json
    deps:
      - runs/kitti/${item.method}/labels_${item.labels}
      - data/prepared/orfd
      - psvdata/__init__.py
      - psvdata/cli/__init__.py
      - psvdata/cli/common.py
      - psvdata/config.py
      - psvdata/errors.py
      - psvdata/geometry
      - psvdata/io.py
      - psvdata/labels.py
      - psvdata/layout.py
      - psvdata/lazycli.py
      - psvdata/readers
      - psvnet/__init__.py
      - psvnet/checkpoint.py
      - psvnet/cli/evaluate.py
      - psvnet/data.py
      - psvnet/diagnose.py
      - psvnet/evaluate.py
      - psvnet/export
      - psvnet/losses.py
      - psvnet/methods/__init__.py
      - psvnet/methods/base.py
      - psvnet/methods/pixelwise.py
      - psvnet/methods/${item.method}.py
      - psvnet/metrics.py
      - psvnet/normal_cues.py
      - psvnet/models/__init__.py
      - psvnet/models/weights.py
      - psvnet/models/${item.method}
      - psvnet/predict.py
      - psvnet/render.py
      - psvnet/resample.py
    params:
      - evaluate
    metrics:
      - evals/kitti_to_orfd/${item.method}/labels_${item.labels}/metrics.json:
          cache: false
    plots:
      - evals/kitti_to_orfd/${item.method}/labels_${item.labels}/metrics_history.csv:
          cache: false
          x: step
          y: val_iou
    outs:
      - evals/kitti_to_orfd/${item.method}/labels_${item.labels}/metrics_per_image.csv
      - evals/kitti_to_orfd/${item.method}/labels_${item.labels}/metrics_pr.csv
      - evals/kitti_to_orfd/${item.method}/labels_${item.labels}/metrics_examples

  cross-evaluate-ours:          # "PSV-Net, ours" (psvx): its networks are PSV-Net's
    matrix:
      labels: [0, 1, 30, 100]
    cmd: >-
      psvnet evaluate --checkpoint runs/kitti/psvx/labels_${item.labels}/model.pt
      --prepared data/prepared/orfd --dataset orfd --fit bottom_crop
      --out evals/kitti_to_orfd/psvx/labels_${item.labels}/metrics.json
    deps:
      - runs/kitti/psvx/labels_${item.labels}
      - data/prepared/orfd
      - psvdata/__init__.py
      - psvdata/cli/__init__.py
      - psvdata/cli/common.py
      - psvdata/config.py
      - psvdata/errors.py
      - psvdata/geometry
      - psvdata/io.py
      - psvdata/labels.py
      - psvdata/layout.py
      - psvdata/lazycli.py
      - psvdata/readers
      - psvnet/__init__.py
      - psvnet/checkpoint.py
      - psvnet/cli/evaluate.py
      - psvnet/data.py
      - psvnet/diagnose.py
      - psvnet/evaluate.py
      - psvnet/export
      - psvnet/losses.py
      - psvnet/methods/__init__.py
      - psvnet/methods/base.py
      - psvnet/methods/psv.py
      - psvnet/metrics.py
      - psvnet/normal_cues.py
      - psvnet/models/__init__.py
      - psvnet/models/psv
      - psvnet/predict.py
      - psvnet/render.py
      - psvnet/resample.py
    params:
      - evaluate
    metrics:
      - evals/kitti_to_orfd/psvx/labels_${item.labels}/metrics.json:
          cache: false
    plots:
      - evals/kitti_to_orfd/psvx/labels_${item.labels}/metrics_history.csv:
          cache: false
          x: step
          y: val_iou
    outs:
      - evals/kitti_to_orfd/psvx/labels_${item.labels}/metrics_per_image.csv
      - evals/kitti_to_orfd/psvx/labels_${item.labels}/metrics_pr.csv
      - evals/kitti_to_orfd/psvx/labels_${item.labels}/metrics_examples

  ablation:                   # Net-I of each PSV-Net variant's 0 % run (its Net-II is the evaluate stage's)
    matrix:
      dataset: [kitti, cityscapes]
      method: [psv, psvx]
    cmd: >-
      psvnet evaluate --checkpoint runs/${item.dataset}/${item.method}/labels_0/model.pt --head net1
      --prepared data/prepared/${item.dataset} --dataset ${item.dataset}
      --out evals/${item.dataset}/${item.method}_net1/labels_0/metrics.json
    deps:
      - runs/${item.dataset}/${item.method}/labels_0
      - data/prepared/${item.dataset}
      - psvdata/__init__.py
      - psvdata/cli/__init__.py
      - psvdata/cli/common.py
      - psvdata/config.py
      - psvdata/errors.py
      - psvdata/geometry
      - psvdata/io.py
      - psvdata/labels.py
      - psvdata/layout.py
      - psvdata/lazycli.py
      - psvdata/readers
      - psvnet/__init__.py
      - psvnet/checkpoint.py
      - psvnet/cli/evaluate.py
      - psvnet/data.py
      - psvnet/diagnose.py
      - psvnet/evaluate.py
      - psvnet/export
      - psvnet/losses.py
      - psvnet/methods/__init__.py
      - psvnet/methods/base.py
      - psvnet/methods/psv.py
      - psvnet/metrics.py
      - psvnet/normal_cues.py
      - psvnet/models/__init__.py
      - psvnet/models/psv
      - psvnet/predict.py
      - psvnet/render.py
      - psvnet/resample.py
    params:
      - evaluate
    metrics:
      - evals/${item.dataset}/${item.method}_net1/labels_0/metrics.json:
          cache: false
    plots:
      - evals/${item.dataset}/${item.method}_net1/labels_0/metrics_history.csv:
          cache: false
    outs:
      - evals/${item.dataset}/${item.method}_net1/labels_0/metrics_per_image.csv
      - evals/${item.dataset}/${item.method}_net1/labels_0/metrics_pr.csv
      - evals/${item.dataset}/${item.method}_net1/labels_0/metrics_examples

  evaluate-reference:         # training-free heads of the 0 % run, no network: init = where Net-II starts (its
    # initial polyline, the prior's 0.5 level line, rendered); geometric = the prior's 0.5 region minus the
    # non-flat measured normals (what the normals and the prior tell Net-I at best: flat sidewalks look like road);
    # barrier = the flat ground reachable from the bottom border without crossing a non-flat pixel (the cue of
    # "PSV-Net, ours", train.psvx: what its Net-II must beat to have learnt anything; the psv run's cue reads the
    # normals only, ours' (barrier-ours, its config) the normals and the change of colour)
    foreach:
      kitti-init: {dataset: kitti, head: init, method: psv}
      cityscapes-init: {dataset: cityscapes, head: init, method: psv}
      kitti-geometric: {dataset: kitti, head: geometric, method: psv}
      cityscapes-geometric: {dataset: cityscapes, head: geometric, method: psv}
      kitti-barrier: {dataset: kitti, head: barrier, method: psv}
      cityscapes-barrier: {dataset: cityscapes, head: barrier, method: psv}
      kitti-barrier-ours: {dataset: kitti, head: barrier, method: psvx}
      cityscapes-barrier-ours: {dataset: cityscapes, head: barrier, method: psvx}
    do:
      cmd: >-
        psvnet evaluate --checkpoint runs/${item.dataset}/${item.method}/labels_0/model.pt --head ${item.head}
        --prepared data/prepared/${item.dataset} --dataset ${item.dataset}
        --out evals/${item.dataset}/${item.method}_${item.head}/labels_0/metrics.json
      deps:
        - runs/${item.dataset}/${item.method}/labels_0
        - data/prepared/${item.dataset}
        - psvdata/__init__.py
        - psvdata/cli/__init__.py
        - psvdata/cli/common.py
        - psvdata/config.py
        - psvdata/errors.py
        - psvdata/geometry
        - psvdata/io.py
        - psvdata/labels.py
        - psvdata/layout.py
        - psvdata/lazycli.py
        - psvdata/readers
        - psvnet/__init__.py
        - psvnet/checkpoint.py
        - psvnet/cli/evaluate.py
        - psvnet/data.py
        - psvnet/diagnose.py
        - psvnet/evaluate.py
        - psvnet/export
        - psvnet/losses.py
        - psvnet/methods/__init__.py
        - psvnet/methods/base.py
        - psvnet/methods/psv.py
        - psvnet/metrics.py
        - psvnet/normal_cues.py
        - psvnet/models/__init__.py
        - psvnet/models/psv
        - psvnet/predict.py
        - psvnet/render.py
        - psvnet/resample.py
      params:
        - evaluate
      metrics:
        - evals/${item.dataset}/${item.method}_${item.head}/labels_0/metrics.json:
            cache: false
      outs:
        - evals/${item.dataset}/${item.method}_${item.head}/labels_0/metrics_per_image.csv
        - evals/${item.dataset}/${item.method}_${item.head}/labels_0/metrics_pr.csv
        - evals/${item.dataset}/${item.method}_${item.head}/labels_0/metrics_history.csv
        - evals/${item.dataset}/${item.method}_${item.head}/labels_0/metrics_examples

  evaluate-prior:             # the trivial reference: the Net-I prior thresholded at 0.5 (no network)
    foreach:
      kitti: {dataset: kitti, test: kitti, out: kitti, fit: resize}
      cityscapes: {dataset: cityscapes, test: cityscapes, out: cityscapes, fit: resize}
      kitti_to_orfd: {dataset: kitti, test: orfd, out: kitti_to_orfd, fit: bottom_crop}
    do:
      cmd: >-
        psvnet evaluate --checkpoint runs/${item.dataset}/psv/labels_0/model.pt --head prior
        --prepared data/prepared/${item.test} --dataset ${item.test} --fit ${item.fit}
        --out evals/${item.out}/prior/labels_0/metrics.json
      deps:
        - runs/${item.dataset}/psv/labels_0
        - data/prepared/${item.test}
        - psvdata/__init__.py
        - psvdata/cli/__init__.py
        - psvdata/cli/common.py
        - psvdata/config.py
        - psvdata/errors.py
        - psvdata/geometry
        - psvdata/io.py
        - psvdata/labels.py
        - psvdata/layout.py
        - psvdata/lazycli.py
        - psvdata/readers
        - psvnet/__init__.py
        - psvnet/checkpoint.py
        - psvnet/cli/evaluate.py
        - psvnet/data.py
        - psvnet/diagnose.py
        - psvnet/evaluate.py
        - psvnet/export
        - psvnet/losses.py
        - psvnet/methods/__init__.py
        - psvnet/methods/base.py
        - psvnet/methods/psv.py
        - psvnet/metrics.py
        - psvnet/normal_cues.py
        - psvnet/models/__init__.py
        - psvnet/models/psv
        - psvnet/predict.py
        - psvnet/render.py
        - psvnet/resample.py
      params:
        - evaluate
      metrics:
        - evals/${item.out}/prior/labels_0/metrics.json:
            cache: false
      outs:
        - evals/${item.out}/prior/labels_0/metrics_per_image.csv
        - evals/${item.out}/prior/labels_0/metrics_pr.csv
        - evals/${item.out}/prior/labels_0/metrics_history.csv
        - evals/${item.out}/prior/labels_0/metrics_examples

  evaluate-indoor:
    cmd: >-
      psvnet evaluate --checkpoint runs/indoor/psv/labels_0/model.pt --prepared data/prepared/indoor
      --dataset indoor --split train --examples 3 --truth data/truth/indoor --out evals/indoor/psv/labels_0/metrics.json
    deps:
      - runs/indoor/psv/labels_0
      - data/prepared/indoor
      - data/truth/indoor
      - psvdata/__init__.py
      - psvdata/cli/__init__.py
      - psvdata/cli/common.py
      - psvdata/config.py
      - psvdata/errors.py
      - psvdata/geometry
      - psvdata/io.py
      - psvdata/labels.py
      - psvdata/layout.py
      - psvdata/lazycli.py
      - psvdata/readers
      - psvnet/__init__.py
      - psvnet/checkpoint.py
      - psvnet/cli/evaluate.py
      - psvnet/data.py
      - psvnet/diagnose.py
      - psvnet/evaluate.py
      - psvnet/export
      - psvnet/losses.py
      - psvnet/methods/__init__.py
      - psvnet/methods/base.py
      - psvnet/methods/psv.py
      - psvnet/metrics.py
      - psvnet/normal_cues.py
      - psvnet/models/__init__.py
      - psvnet/models/psv
      - psvnet/predict.py
      - psvnet/render.py
      - psvnet/resample.py
    params:
      - evaluate
    metrics:
      - evals/indoor/psv/labels_0/metrics.json:
          cache: false
    outs:
      - evals/indoor/psv/labels_0/metrics_per_image.csv
      - evals/indoor/psv/labels_0/metrics_pr.csv
      - evals/indoor/psv/labels_0/metrics_history.csv
      - evals/indoor/psv/labels_0/metrics_examples

  speed:
    cmd: >-
      psvnet bench --json evals/speed.json --repeats ${speed.repeats} --size ${speed.size}
      --variants ${speed.variants} --no-naive
    deps:
      - psvdata/__init__.py
      - psvdata/bench.py
      - psvdata/cli/__init__.py
      - psvdata/cli/common.py
      - psvdata/config.py
      - psvdata/convert
      - psvdata/errors.py
      - psvdata/geometry
      - psvdata/io.py
      - psvdata/labels.py
      - psvdata/layout.py
      - psvdata/lazycli.py
      - psvdata/memory.py
      - psvdata/prior.py
      - psvdata/readers
      - psvdata/synth
      - psvnet/__init__.py
      - psvnet/api.py
      - psvnet/bench.py
      - psvnet/checkpoint.py
      - psvnet/cli/__init__.py
      - psvnet/cli/bench.py
      - psvnet/cli/train.py
      - psvnet/data.py
      - psvnet/export
      - psvnet/losses.py
      - psvnet/methods
      - psvnet/metrics.py
      - psvnet/normal_cues.py
      - psvnet/models
      - psvnet/planner
      - psvnet/render.py
      - psvnet/resample.py
      - psvnet/resample_numba.py
      - psvnet/train.py
      - psvnet/train_config.py
      - psvnet/train_monitor.py
    params:
      - speed
    outs:
      - evals/speed.json:
          cache: false

  plan:
    cmd: psvnet plan --route --out reports/planner --no-progress
    deps:
      - psvdata/__init__.py
      - psvdata/cli/__init__.py
      - psvdata/cli/common.py
      - psvdata/config.py
      - psvdata/errors.py
      - psvdata/geometry
      - psvdata/io.py
      - psvdata/labels.py
      - psvdata/layout.py
      - psvdata/lazycli.py
      - psvdata/readers
      - psvdata/synth
      - psvnet/__init__.py
      - psvnet/checkpoint.py
      - psvnet/cli/plan.py
      - psvnet/data.py
      - psvnet/losses.py
      - psvnet/methods
      - psvnet/metrics.py
      - psvnet/normal_cues.py
      - psvnet/models
      - psvnet/planner
      - psvnet/render.py
      - psvnet/resample.py
    params:
      - planner
    outs:
      - reports/planner:
          cache: false

  plan-predicted:             # the same route, each step predict (PSV-Net, KITTI, 0% labels) -> plan -> pick
    cmd: >-
      psvnet plan --route --checkpoint runs/kitti/psv/labels_0/model.pt
      --out reports/planner_predicted --no-progress
    deps:
      - runs/kitti/psv/labels_0
      - psvdata/__init__.py
      - psvdata/cli/__init__.py
      - psvdata/cli/common.py
      - psvdata/config.py
      - psvdata/errors.py
      - psvdata/geometry
      - psvdata/io.py
      - psvdata/labels.py
      - psvdata/layout.py
      - psvdata/lazycli.py
      - psvdata/readers
      - psvdata/synth
      - psvnet/__init__.py
      - psvnet/checkpoint.py
      - psvnet/cli/plan.py
      - psvnet/data.py
      - psvnet/losses.py
      - psvnet/methods/__init__.py
      - psvnet/methods/base.py
      - psvnet/methods/psv.py
      - psvnet/metrics.py
      - psvnet/normal_cues.py
      - psvnet/models/__init__.py
      - psvnet/models/psv
      - psvnet/planner
      - psvnet/render.py
      - psvnet/resample.py
    params:
      - planner
    outs:
      - reports/planner_predicted:
          cache: false

  seeds:                      # the PSV-Net rows at 0 % over training seeds, test split, paired bootstrap intervals
    foreach: [kitti, cityscapes]
    do:
      cmd: >-
        psvnet seeds --dataset ${item} --methods ${seeds.methods} --seeds ${seeds.seeds}
        --cross orfd=data/prepared/orfd --out evals/seeds/${item}.json --runs runs/seeds
      deps:
        - data/prepared/${item}
        - data/prepared/orfd
        - data/priors/${item}.npy
        - psvdata/__init__.py
        - psvdata/cli/__init__.py
        - psvdata/cli/common.py
        - psvdata/config.py
        - psvdata/errors.py
        - psvdata/geometry
        - psvdata/io.py
        - psvdata/labels.py
        - psvdata/layout.py
        - psvdata/lazycli.py
        - psvdata/prior.py
        - psvdata/readers
        - psvnet/__init__.py
        - psvnet/checkpoint.py
        - psvnet/cli/seeds.py
        - psvnet/data.py
        - psvnet/diagnose.py
        - psvnet/evaluate.py
        - psvnet/export
        - psvnet/intervals.py
        - psvnet/losses.py
        - psvnet/methods/__init__.py
        - psvnet/methods/base.py
        - psvnet/methods/psv.py
        - psvnet/metrics.py
        - psvnet/normal_cues.py
        - psvnet/models/__init__.py
        - psvnet/models/psv
        - psvnet/predict.py
        - psvnet/render.py
        - psvnet/resample.py
        - psvnet/seeds.py
        - psvnet/train.py
        - psvnet/train_config.py
        - psvnet/train_monitor.py
      params:
        - seeds
        - train.common
        - train.psv
        - train.psvx
        - datasets.${item}
      outs:
        - runs/seeds/${item}
        - evals/seeds/${item}.md:
            cache: false
      metrics:
        - evals/seeds/${item}.json:
            cache: false

  report:
    cmd: >-
      psvnet report --runs evals --out reports --speed evals/speed.json
      --dataflow-checkpoint runs/kitti/psv/labels_0/model.pt --dataflow-prepared data/prepared/kitti
    deps:
      - evals
      - runs/kitti/psv/labels_0
      - data/prepared/kitti
      - reports/planner_route/outdoor/exact
      - reports/planner_route/outdoor/predicted
      - reports/planner_route/indoor/exact
      - reports/planner_route/indoor/predicted
      - reports/planner_route/outdoor/predicted_ours
      - reports/planner_route/indoor/predicted_ours
      - psvdata/__init__.py
      - psvdata/cli/__init__.py
      - psvdata/cli/common.py
      - psvdata/config.py
      - psvdata/errors.py
      - psvdata/geometry
      - psvdata/io.py
      - psvdata/labels.py
      - psvdata/layout.py
      - psvdata/lazycli.py
      - psvdata/readers
      - psvnet/__init__.py
      - psvnet/checkpoint.py
      - psvnet/cli/report.py
      - psvnet/data.py
      - psvnet/diagnose.py
      - psvnet/evaluate.py
      - psvnet/export
      - psvnet/losses.py
      - psvnet/methods
      - psvnet/metrics.py
      - psvnet/normal_cues.py
      - psvnet/models
      - psvnet/predict.py
      - psvnet/render.py
      - psvnet/report
      - psvnet/resample.py
    params:
      - report
    outs:
      - reports/README.md:
          cache: false
      - reports/summary.json:
          cache: false
      - reports/label_efficiency_kitti.png:
          cache: false
      - reports/label_efficiency_kitti.csv:
          cache: false
      - reports/label_efficiency_cityscapes.png:
          cache: false
      - reports/label_efficiency_cityscapes.csv:
          cache: false
      - reports/domain_adaptation.md:
          cache: false
      - reports/domain_adaptation.tex:
          cache: false
      - reports/domain_adaptation.csv:
          cache: false
      - reports/ablation.md:
          cache: false
      - reports/ablation.tex:
          cache: false
      - reports/ablation.csv:
          cache: false
      - reports/qualitative_kitti.png:
          cache: false
      - reports/qualitative_cityscapes.png:
          cache: false
      - reports/dataflow.png:
          cache: false
      - reports/indoor_examples.png:
          cache: false
      - reports/speed.md:
          cache: false
      - reports/speed.csv:
          cache: false
      - reports/training_runs.md:
          cache: false
      - reports/training_runs.csv:
          cache: false
      - reports/training_curves.png:
          cache: false

  # Deployment in a new world, the paper's way (issue 12): unlabelled frames of the route world's training
  # seeds (never its test routes) -> the prepared layout -> a prior without labels -> PSV-Net at 0 % labels
  # (the train.common budget) -> the closed loop on its predictions, beside the exact-mask control run.
  route-frames:
    foreach: [outdoor, indoor]
    do:
      cmd: psvnet plan --route --world ${item} --write-frames data/raw/route_${item} --no-progress
      deps:
        - psvdata/__init__.py
        - psvdata/cli/__init__.py
        - psvdata/cli/common.py
        - psvdata/config.py
        - psvdata/errors.py
        - psvdata/geometry
        - psvdata/io.py
        - psvdata/labels.py
        - psvdata/layout.py
        - psvdata/lazycli.py
        - psvdata/readers
        - psvdata/synth
        - psvnet/__init__.py
        - psvnet/checkpoint.py
        - psvnet/cli/plan.py
        - psvnet/data.py
        - psvnet/losses.py
        - psvnet/methods
        - psvnet/metrics.py
        - psvnet/normal_cues.py
        - psvnet/models
        - psvnet/planner
        - psvnet/render.py
        - psvnet/resample.py
      params:
        - planner
      outs:
        - data/raw/route_${item}

  route-convert:
    foreach: [outdoor, indoor]
    do:
      cmd: psvdata convert indoor --root data/raw/route_${item} --out data/prepared/route_${item} --quiet
      deps:
        - data/raw/route_${item}
        - psvdata/__init__.py   # __version__: part of each frame's fingerprint
        - psvdata/cli/__init__.py
        - psvdata/cli/common.py
        - psvdata/cli/convert.py
        - psvdata/config.py
        - psvdata/convert/__init__.py
        - psvdata/convert/frame.py
        - psvdata/convert/registry.py
        - psvdata/convert/runner.py
        - psvdata/convert/shards.py
        - psvdata/convert/workers.py
        - psvdata/convert/indoor.py
        - psvdata/errors.py
        - psvdata/geometry
        - psvdata/io.py
        - psvdata/labels.py
        - psvdata/layout.py
        - psvdata/lazycli.py
        - psvdata/memory.py
        - psvdata/readers/__init__.py
        - psvdata/readers/base.py
        - psvdata/readers/indoor.py
      params:
        - convert.indoor
      outs:
        - data/prepared/route_${item}

  route-prior:                # parametric, no labels: the INDOOR shape, and the outdoor world's (prior.route_outdoor)
    foreach:
      indoor: {section: indoor}
      outdoor: {section: route_outdoor}
    do:
      cmd: >-
        psvdata prior --dataset indoor --section ${item.section} --prepared data/prepared/route_${key} --parametric
        --out data/priors/route_${key}.npy
      deps:
        - data/prepared/route_${key}
        - psvdata/__init__.py
        - psvdata/cli/__init__.py
        - psvdata/cli/common.py
        - psvdata/cli/prior.py
        - psvdata/config.py
        - psvdata/errors.py
        - psvdata/io.py
        - psvdata/labels.py
        - psvdata/layout.py
        - psvdata/lazycli.py
        - psvdata/prior.py
        - psvdata/readers
      params:
        - prior.${item.section}
      outs:
        - data/priors/route_${key}.npy
        - data/priors/route_${key}.png
        - data/priors/route_${key}.json

  route-train:                # dataset: the params section (input size, vertices) the run takes
    foreach:
      outdoor: {dataset: route_outdoor, prior: data/priors/route_outdoor.npy}
      indoor: {dataset: indoor, prior: data/priors/route_indoor.npy}
    do:
      cmd: >-
        psvnet train --prepared data/prepared/route_${key} --dataset ${item.dataset} --prior ${item.prior}
        --method psv --labels 0% --out runs/route_${key}/psv/labels_0
      deps:
        - data/prepared/route_${key}
        - ${item.prior}
        - psvdata/__init__.py
        - psvdata/cli/__init__.py
        - psvdata/cli/common.py
        - psvdata/config.py
        - psvdata/errors.py
        - psvdata/io.py
        - psvdata/labels.py
        - psvdata/layout.py
        - psvdata/lazycli.py
        - psvdata/prior.py
        - psvnet/__init__.py
        - psvnet/checkpoint.py
        - psvnet/cli/train.py
        - psvnet/data.py
        - psvnet/losses.py
        - psvnet/methods/__init__.py
        - psvnet/methods/base.py
        - psvnet/methods/psv.py
        - psvnet/metrics.py
        - psvnet/normal_cues.py
        - psvnet/models/__init__.py
        - psvnet/models/psv
        - psvnet/render.py
        - psvnet/resample.py
        - psvnet/train.py
        - psvnet/train_config.py
        - psvnet/train_monitor.py
      params:
        - train.common
        - train.psv
        - datasets.${item.dataset}
      outs:
        - runs/route_${key}/psv/labels_0

  route-train-ours:           # "PSV-Net, ours" (psvx) in the same worlds: train.psv + train.psvx
    foreach:
      outdoor: {dataset: route_outdoor, prior: data/priors/route_outdoor.npy}
      indoor: {dataset: indoor, prior: data/priors/route_indoor.npy}
    do:
      cmd: >-
        psvnet train --prepared data/prepared/route_${key} --dataset ${item.dataset} --prior ${item.prior}
        --method psvx --labels 0% --out runs/route_${key}/psvx/labels_0
      deps:
        - data/prepared/route_${key}
        - ${item.prior}
        - psvdata/__init__.py
        - psvdata/cli/__init__.py
        - psvdata/cli/common.py
        - psvdata/config.py
        - psvdata/errors.py
        - psvdata/io.py
        - psvdata/labels.py
        - psvdata/layout.py
        - psvdata/lazycli.py
        - psvdata/prior.py
        - psvnet/__init__.py
        - psvnet/checkpoint.py
        - psvnet/cli/train.py
        - psvnet/data.py
        - psvnet/losses.py
        - psvnet/methods/__init__.py
        - psvnet/methods/base.py
        - psvnet/methods/psv.py
        - psvnet/metrics.py
        - psvnet/normal_cues.py
        - psvnet/models/__init__.py
        - psvnet/models/psv
        - psvnet/render.py
        - psvnet/resample.py
        - psvnet/train.py
        - psvnet/train_config.py
        - psvnet/train_monitor.py
      params:
        - train.common
        - train.psv
        - train.psvx
        - datasets.${item.dataset}
      outs:
        - runs/route_${key}/psvx/labels_0

  route-exact:                # control: the test routes (planner.route.<world>.seeds) on exact masks
    foreach: [outdoor, indoor]
    do:
      cmd: psvnet plan --route --world ${item} --out reports/planner_route/${item}/exact --no-progress
      deps:
        - psvdata/__init__.py
        - psvdata/cli/__init__.py
        - psvdata/cli/common.py
        - psvdata/config.py
        - psvdata/errors.py
        - psvdata/geometry
        - psvdata/io.py
        - psvdata/labels.py
        - psvdata/layout.py
        - psvdata/lazycli.py
        - psvdata/readers
        - psvdata/synth
        - psvnet/__init__.py
        - psvnet/checkpoint.py
        - psvnet/cli/plan.py
        - psvnet/data.py
        - psvnet/losses.py
        - psvnet/methods
        - psvnet/metrics.py
        - psvnet/normal_cues.py
        - psvnet/models
        - psvnet/planner
        - psvnet/render.py
        - psvnet/resample.py
      params:
        - planner
      outs:
        - reports/planner_route/${item}/exact:
            cache: false

  route-predicted:            # the same test routes, each step predict (E2 of the route_<world> run) -> plan
    foreach: [outdoor, indoor]
    do:
      cmd: >-
        psvnet plan --route --world ${item} --checkpoint runs/route_${item}/psv/labels_0/model.pt
        --out reports/planner_route/${item}/predicted --no-progress
      deps:
        - runs/route_${item}/psv/labels_0
        - psvdata/__init__.py
        - psvdata/cli/__init__.py
        - psvdata/cli/common.py
        - psvdata/config.py
        - psvdata/errors.py
        - psvdata/geometry
        - psvdata/io.py
        - psvdata/labels.py
        - psvdata/layout.py
        - psvdata/lazycli.py
        - psvdata/readers
        - psvdata/synth
        - psvnet/__init__.py
        - psvnet/checkpoint.py
        - psvnet/cli/plan.py
        - psvnet/data.py
        - psvnet/losses.py
        - psvnet/methods/__init__.py
        - psvnet/methods/base.py
        - psvnet/methods/psv.py
        - psvnet/metrics.py
        - psvnet/normal_cues.py
        - psvnet/models/__init__.py
        - psvnet/models/psv
        - psvnet/planner
        - psvnet/render.py
        - psvnet/resample.py
      params:
        - planner
      outs:
        - reports/planner_route/${item}/predicted:
            cache: false

  route-predicted-ours:       # the same test routes on "PSV-Net, ours" (E2 of the route_<world> psvx run)
    foreach: [outdoor, indoor]
    do:
      cmd: >-
        psvnet plan --route --world ${item} --checkpoint runs/route_${item}/psvx/labels_0/model.pt
        --out reports/planner_route/${item}/predicted_ours --no-progress
      deps:
        - runs/route_${item}/psvx/labels_0
        - psvdata/__init__.py
        - psvdata/cli/__init__.py
        - psvdata/cli/common.py
        - psvdata/config.py
        - psvdata/errors.py
        - psvdata/geometry
        - psvdata/io.py
        - psvdata/labels.py
        - psvdata/layout.py
        - psvdata/lazycli.py
        - psvdata/readers
        - psvdata/synth
        - psvnet/__init__.py
        - psvnet/checkpoint.py
        - psvnet/cli/plan.py
        - psvnet/data.py
        - psvnet/losses.py
        - psvnet/methods/__init__.py
        - psvnet/methods/base.py
        - psvnet/methods/psv.py
        - psvnet/metrics.py
        - psvnet/normal_cues.py
        - psvnet/models/__init__.py
        - psvnet/models/psv
        - psvnet/planner
        - psvnet/render.py
        - psvnet/resample.py
      params:
        - planner
      outs:
        - reports/planner_route/${item}/predicted_ours:
            cache: false

plots:                        # `dvc plots show`: label-efficiency curves (mIoU against % labels)
  - label_efficiency:
      x: label_percent
      y:
        reports/label_efficiency_kitti.csv: miou_mean
        reports/label_efficiency_cityscapes.csv: miou_mean
