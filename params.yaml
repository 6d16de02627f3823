# Demo profile: synthetic data, small sizes, short schedules; `make demo` runs it end to end on
# 2 CPU cores. The paper profile (real data roots, paper sizes and schedules) is params-paper.yaml:
#   cp params-paper.yaml params.yaml && dvc repro      (see README, "Paper profile")
raw:                          # raw dataset roots read by `convert` (paper profile: the real downloads)
  kitti: data/raw/kitti
  cityscapes: data/raw/cityscapes
  orfd: data/raw/orfd
  indoor: data/raw/indoor

synth:                        # psvdata synth <dataset>: procedural scenes in the raw formats
  # Sizes of the evidence (frames are seeded one by one, so adding frames keeps the earlier ones): KITTI 40 per
  # category (um + umm converted: 80 labelled, 20 test, 60 train of which 12 validation), Cityscapes 48 train (10
  # validation) + 30 val (its test split), ORFD 40 test frames: validation large enough to choose on, tests large
  # enough for bootstrap intervals of about +-0.03.
  kitti: {frames: 40, test_frames: 1, categories: [um, umm, uu], width: 1242, height: 375, seed: 0, jobs: 2}
  cityscapes: {frames: 48, val_frames: 30, width: 768, height: 384, seed: 1, jobs: 2}
  orfd: {frames: 4, val_frames: 2, test_frames: 40, frames_per_sequence: 4, width: 640, height: 360, seed: 2, jobs: 2}
  indoor: {frames: 6, frames_per_sequence: 3, width: 640, height: 480, seed: 3, jobs: 2}

convert:                      # psvdata convert <dataset>: raw tree -> prepared layout
  kitti: {categories: [um, umm], test_fraction: 0.25, split_seed: 0, depth_source: velodyne, densify: linear,
          horizon_mask: true, include_testing: false, require_gt: true, jobs: 2, on_error: fail}
  cityscapes: {cities: [], max_depth: 80.0, ignore_void: true, horizon_mask: false, jobs: 2, on_error: fail}
  orfd: {ignore_sky: false, require_gt: true, horizon_mask: false, jobs: 2, on_error: fail}
  indoor: {horizon_mask: false, jobs: 2, on_error: fail}

prior:                        # psvdata prior: the Net-I prior
  kitti: {n: 10, seed: 0, alpha: 1.0, split: train}
  cityscapes: {n: 10, seed: 0, alpha: 1.0, split: train}
  indoor: {parametric: true, size: [96, 128], horizon: 0.45, top_width: 0.15, bottom_width: 0.5, softness: 0.03}
  # the outdoor route world (no labels): the KITTI camera's horizon (cy / H), an 8 m road's width at the
  # bottom row (z = 5.9 m); pseudo-count 3: a guessed shape, held less surely than 10 agreeing labels
  route_outdoor: {parametric: true, n: 3, horizon: 0.46, top_width: 0.02, bottom_width: 0.39, softness: 0.03}

datasets:                     # per-dataset training inputs: `psvnet train --dataset D` needs no other path
  kitti: {prepared: data/prepared/kitti, prior: data/priors/kitti.npy, input_size: [64, 208], runs: runs,
          psv: {vertices: 30}}
  cityscapes: {prepared: data/prepared/cityscapes, prior: data/priors/cityscapes.npy, input_size: [64, 128],
               runs: runs, psv: {vertices: 50, lr1: 0.003, decoder_lr: 0.03, lr2: 0.0003}}
  indoor: {prepared: data/prepared/indoor, prior: data/priors/indoor.npy, input_size: [96, 128], runs: runs,
           psv: {vertices: 30}}
  # Deployment in the outdoor route world (no baseline drives it; README "Navigating a new world" lists what
  # was tried): the frames' 128x416 area-halved to 96x312, a mixture of 4 non-navigable colours in Net-I, no
  # edge-length term and a 2 px renderer temperature in Net-II (a notch down to a post's base), 800 steps.
  route_outdoor: {prepared: data/prepared/route_outdoor, prior: data/priors/route_outdoor.npy, input_size: [96, 312],
                  runs: runs, steps: 800, psv: {vertices: 50, nonnav_components: 4, render_tau: 2.0, edge_weight: 0.0}}

train:                        # psvnet train (psvnet/train.py: the budget rule, validation, monitoring)
  # One budget for every method and label fraction: `steps` optimiser steps of `batch_size` frames
  # (rounded up to whole epochs of the set a run trains on: a 1 % run of one frame gets as many
  # updates as a 100 % run). No method section departs from it in the demo (null: the common value). A seeded 20 % of the
  # labelled training frames is held out for validation (curves, model selection) for every run.
  common: {steps: 200, epochs: null, batch_size: 2, seed: 0, label_seed: 0, device: cpu, num_workers: 0, monitor_frames: 8,
           val_fraction: 0.2, val_every: 25, bn_frames: 16, select: best_val}
  # Learning rates (every method): one tuning protocol, `psvnet tune` (evals/tuning/, README "Learning rates"): the
  # published rates x {1/3, 1, 3} at 30 % labels, chosen on validation; KITTI's choice here (INDOOR and the route
  # worlds, which have no labels to tune on, take it too), Cityscapes' in datasets.cityscapes where it differs.
  # PSV-Net: Net-I trains the first 60 % of the run, then freezes (paper: 3 of 15 epochs; the demo's
  # short runs need ~100 Net-I steps to leave the prior). Checkpoint: the common rule (a 0 % run keeps its last).
  psv: {n_aux: 3, net1_base: 8, net1_levels: 3, decoder_kernel: 1, net2_base: 8, gcn_hidden: 64,
        gcn_blocks: 2, net2_input: normals, lr1: 0.0003333, decoder_lr: 0.003333, lr2: 3.333e-05, edge_weight: 0.02,
        freeze_net1_at: 0.6,
        gumbel_start: 1.0, gumbel_end: 0.5, sigma: 0.3, mc_samples: 2, kl_weight: 1.0, ce_weight: 1.0,
        lambda_ssim: 0.8, lambda_mse: 0.2, render_mode: polygon, render_tau: 1.0, render_band: 8.0,
        render_margin: 3.0}
  # "PSV-Net, ours" (method psvx): every train.psv value, then these departures, adopted on validation
  # (`psvnet departures`, evals/departures/; README "Departures"). The paper-faithful row stays `psv`.
  psvx: {prior_mode: barrier, barrier_weight: 0.8, barrier_floor: 0.0, barrier_dilate: 1, net2_barrier: true,
         barrier_colour: 0.03, lr1: 0.003, decoder_lr: 0.03, lr2: 0.0003}
  # Baselines: their published recipes keep the checkpoint of the best validation score, the common rule above.
  sne: {epochs: null, batch_size: null, depth: 18, pretrained: null, rgb_norm: imagenet, lr: 0.003, momentum: 0.9, weight_decay: 0.0005,
        lr_step_epochs: 25, lr_gamma: 0.9}
  "off": {epochs: null, batch_size: null, variant: b0, embed_dim: 256, drop_path_rate: 0.1, rgb_norm: imagenet, lr: 0.003, momentum: 0.9,
        weight_decay: 0.0005, lr_step_epochs: 25, lr_gamma: 0.9}

evaluate: {split: test, head: null, fit: resize, threshold: 0.5, batch_size: 4, examples: 3, kitti_bev: true,
           device: cpu, data_source: synthetic, diagnose: true}   # data_source: synthetic | real (stated in the reports)

# psvnet seeds: the PSV-Net rows at 0 % labels retrained under these seeds (seed 0 = the train stage's run) and
# scored on test with paired bootstrap intervals over images x seeds (evals/seeds/; README "What the test split says")
seeds: {methods: "psv,psvx", seeds: "0,1,2"}

report: {methods: [sne, "off", psv, psvx], fractions: [0.0, 0.01, 0.3, 1.0], curve_datasets: [kitti, cityscapes],
         domain_train: kitti, domain_test: orfd, ablation_datasets: [kitti, cityscapes], ablation_fraction: 0.0,
         ablation_reduction: pooled, qualitative_frames: 3, indoor_frames: 3, dataflow_split: test,
         dataflow_frame: null, dataflow_method: psv, dpi: 110, data_source: synthetic}

speed: {repeats: 3, size: 192x624, variants: demo}   # the `speed` stage (README figures: `make bench`)

planner:                      # psvnet plan (SEDF + motion primitives); no published values: demo = paper
  n_primitives: 21
  max_curvature: 0.1
  arc_length_m: 15.0
  n_samples: 48
  clearance_radius_m: 2.0
  min_clearance_m: 1.1
  bev_resolution_m: 0.1
  bottom_margin: 0.02
  w_collision: 1.0
  w_target: 2.0
  fx: 721.5377
  fy: 721.5377
  cx: 609.5593
  cy: 172.854
  image_size: [375, 1242]
  camera_height_m: 1.65
  camera_pitch_rad: 0.0
  route:                      # psvnet plan --route [--world W]: the plain world's keys; outdoor / indoor override them
    image_size: [188, 621]
    resolution_m: 0.05
    road_width_m: 8.0
    straight_m: 25.0
    bend_deg: 30.0
    bend_length_m: 30.0
    n_obstacles: 4
    obstacle_radius_m: [0.5, 0.8]
    obstacle_height_m: [1.0, 1.5]
    obstacle_offset_m: [1.2, 2.2]
    step_m: 2.0
    lookahead_m: 15.0
    goal_radius_m: 3.0
    max_steps: 60
    vehicle_width_m: 1.8
    vehicle_length_m: 4.0
    front_overhang_m: 2.0
    check_every_m: 0.25
    seed: 0
    world: plain              # plain (painted road, flat plain) | outdoor | indoor (psvnet/planner/worlds.py)
    second_bend_deg: 0.0
    curb_height_m: [0.12, 0.15]
    verge_width_m: 1.5
    wall_height_m: [2.0, 4.0]
    n_parked: 0
    parked_size_m: [1.8, 4.2, 1.5]
    feature_every_m: 1.5
    seeds: []                 # test routes of a multi-seed run (reports/planner_route)
    train_seeds: []           # routes whose frames make the unlabelled training set (never a test seed)
    frame_jitter_deg: 0.0
    depth_scale: 1000.0
    outdoor:                  # a road between curbs, raised verges under shrubs, walls, parked cars, posts
      planner: {arc_length_m: 12.0}   # the KITTI camera of the planner section
      image_size: [128, 416]
      road_width_m: 8.0
      straight_m: 20.0
      bend_deg: 35.0
      bend_length_m: 25.0
      second_bend_deg: -35.0
      n_obstacles: 3
      obstacle_radius_m: [0.3, 0.5]
      obstacle_height_m: [1.9, 2.5]
      obstacle_offset_m: [1.0, 1.5]
      n_parked: 3
      feature_every_m: 0.35
      wall_height_m: [2.0, 5.0]
      max_steps: 80
      seeds: [3, 4, 5]             # test routes; 0-2 were driven while the settings were chosen (search)
      train_seeds: [100, 101, 102, 103]
      frame_jitter_deg: 6.0
      depth_scale: 256.0
    indoor:                   # a corridor: walls, doorways, furniture, people; the INDOOR camera
      planner: {n_primitives: 21, max_curvature: 0.6, arc_length_m: 2.5, n_samples: 32, clearance_radius_m: 0.6,
                min_clearance_m: 0.35, bev_resolution_m: 0.03, fx: 525.0, fy: 525.0, cx: 319.5, cy: 239.5,
                image_size: [480, 640], camera_height_m: 0.8, camera_pitch_rad: 0.26}
      image_size: [120, 160]
      resolution_m: 0.02
      road_width_m: 2.4
      straight_m: 5.0
      bend_deg: 45.0
      bend_length_m: 4.0
      second_bend_deg: -45.0
      n_obstacles: 3
      obstacle_radius_m: [0.2, 0.25]
      obstacle_height_m: [1.6, 1.85]
      obstacle_offset_m: [0.35, 0.55]
      n_parked: 2
      parked_size_m: [0.5, 1.0, 0.9]
      wall_height_m: [2.5, 2.7]
      feature_every_m: 3.0
      step_m: 0.4
      lookahead_m: 2.5
      goal_radius_m: 0.8
      max_steps: 90
      vehicle_width_m: 0.5
      vehicle_length_m: 0.6
      front_overhang_m: 0.3
      check_every_m: 0.05
      seeds: [3, 4, 5]             # test routes; 0-2 were driven while the settings were chosen (search)
      train_seeds: [100, 101, 102, 103, 104, 105]
      frame_jitter_deg: 10.0
      depth_scale: 1000.0
