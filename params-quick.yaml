# The quick profile of `make demo` (psvnet/demo.py): merged onto params.yaml (nested keys merged, other values
# replaced), run in demo/ so the committed evidence (evals/, reports/) is never touched. Toy sizes: every stage
# of dvc.yaml runs (the whole matrix) in <= 10 minutes on 2 cores; its numbers are a smoke test, not evidence.
synth:
  kitti: {width: 621, height: 188, frames: 5, test_frames: 1, categories: [um, umm], jobs: 1}
  cityscapes: {width: 256, height: 128, frames: 8, val_frames: 4, jobs: 1}
  orfd: {width: 160, height: 90, frames: 1, val_frames: 1, test_frames: 2, frames_per_sequence: 2, jobs: 1}
  indoor: {width: 80, height: 60, frames: 2, frames_per_sequence: 2, jobs: 1}
convert:
  kitti: {test_fraction: 0.3, jobs: 1}
  cityscapes: {jobs: 1}
  orfd: {jobs: 1}
  indoor: {jobs: 1}
prior: {kitti: {n: 4}, cityscapes: {n: 4}, indoor: {size: [24, 32]}}
datasets:
  kitti: {input_size: [48, 160], psv: {vertices: 16}}
  cityscapes: {input_size: [48, 96], psv: {vertices: 16}}
  indoor: {input_size: [24, 32], psv: {vertices: 8}}
  route_outdoor: {input_size: [24, 78], steps: 10, psv: {vertices: 8}}
train:
  common: {steps: 40, monitor_frames: 1, val_every: 10}
  psv: {net1_base: 4, net1_levels: 2, net2_base: 4, gcn_hidden: 16, gcn_blocks: 1, freeze_net1_at: 0.5}
  "off": {embed_dim: 32}
evaluate: {examples: 1}
seeds: {seeds: "0,1"}
report: {qualitative_frames: 1, indoor_frames: 1}
speed: {repeats: 1, size: 32x96}
planner:
  route:
    image_size: [94, 310]
    straight_m: 12.0
    bend_deg: 20.0
    bend_length_m: 16.0
    n_obstacles: 2
    max_steps: 30
    seed: 3
    outdoor: {image_size: [32, 104], straight_m: 6.0, bend_length_m: 6.0, max_steps: 3, seeds: [0], train_seeds: [100]}
    indoor: {image_size: [24, 32], straight_m: 2.0, bend_length_m: 1.5, max_steps: 3, seeds: [0], train_seeds: [100]}
