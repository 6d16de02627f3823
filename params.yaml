# Demo profile: synthetic data, small sizes, short schedules; `make demo` runs it end to end on
# 2 CPU cores. The paper profile (real data roots, paper sizes and schedules) is params-paper.yaml:
#   cp params-paper.yaml params.yaml && dvc repro      (see README, "Paper profile")
data_source: synthetic        # synthetic | real (recorded in metrics and reports)

synth:                        # psvdata synth <dataset>: procedural scenes in the raw formats
  kitti: {frames: 12, test_frames: 1, categories: [um, umm, uu], width: 1242, height: 375, seed: 0, jobs: 2}
  cityscapes: {frames: 16, val_frames: 6, width: 768, height: 384, seed: 1, jobs: 2}
  orfd: {frames: 4, val_frames: 2, test_frames: 8, frames_per_sequence: 4, width: 640, height: 360, seed: 2, jobs: 2}
  indoor: {frames: 6, frames_per_sequence: 3, width: 640, height: 480, seed: 3, jobs: 2}

convert:                      # psvdata convert <dataset>: raw tree -> prepared layout
  kitti: {categories: [um, umm], test_fraction: 0.25, split_seed: 0, depth_source: velodyne, densify: linear,
          horizon_mask: true, include_testing: false, jobs: 2, on_error: fail}
  cityscapes: {cities: [], max_depth: 80.0, ignore_void: false, horizon_mask: false, jobs: 2, on_error: fail}
  orfd: {ignore_sky: false, require_gt: true, horizon_mask: false, jobs: 2, on_error: fail}
  indoor: {horizon_mask: false, jobs: 2, on_error: fail}

prior:                        # psvdata prior: the Net-I prior
  kitti: {n: 10, seed: 0, alpha: 1.0, split: train}
  cityscapes: {n: 10, seed: 0, alpha: 1.0, split: train}
  indoor: {parametric: true, size: [96, 128], horizon: 0.45, top_width: 0.15, bottom_width: 0.5, softness: 0.03}
