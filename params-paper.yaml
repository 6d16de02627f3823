# Paper profile: the real datasets at the paper's sizes and schedules (Chen et al., RA-L 2023).
# Use:  cp params-paper.yaml params.yaml  (edit the `raw` roots)  then  dvc repro report
# (`dvc repro report` reproduces everything the report needs from the real roots; the `synth` stages
# are not upstream of it once `raw` points at real data). Needs a GPU for reasonable run times.
raw:                          # where the downloaded datasets are (layouts in README, "Datasets")
  kitti: /datasets/kitti_road               # data_road.zip + data_road_velodyne.zip merged
  cityscapes: /datasets/cityscapes          # leftImg8bit, disparity, camera, gtFine
  orfd: /datasets/ORFD                      # training / validation / testing
  indoor: /datasets/indoor                  # <sequence>/{rgb,depth}/ + camera.json

synth:                        # unused by `dvc repro report`; kept small in case `dvc repro` runs them
  kitti: {frames: 1, test_frames: 1, categories: [um, umm, uu], width: 1242, height: 375, seed: 0, jobs: 2}
  cityscapes: {frames: 1, val_frames: 1, width: 2048, height: 1024, seed: 1, jobs: 2}
  orfd: {frames: 1, val_frames: 1, test_frames: 1, frames_per_sequence: 1, width: 1280, height: 720, seed: 2, jobs: 2}
  indoor: {frames: 1, frames_per_sequence: 1, width: 640, height: 480, seed: 3, jobs: 2}

convert:
  kitti: {categories: [um, umm], test_fraction: 0.25, split_seed: 0, depth_source: velodyne, densify: linear,
          horizon_mask: true, include_testing: false, require_gt: true, jobs: 8, on_error: skip}
  cityscapes: {cities: [], max_depth: 80.0, ignore_void: true, horizon_mask: false, jobs: 8, on_error: skip}
  orfd: {ignore_sky: false, require_gt: true, horizon_mask: false, jobs: 8, on_error: skip}
  indoor: {horizon_mask: false, jobs: 8, on_error: skip}

prior:
  kitti: {n: 10, seed: 0, alpha: 1.0, split: train}
  cityscapes: {n: 10, seed: 0, alpha: 1.0, split: train}
  indoor: {parametric: true, size: [384, 512], horizon: 0.45, top_width: 0.15, bottom_width: 0.5, softness: 0.03}
  # the outdoor route world (no labels): the KITTI camera's horizon (cy / H), an 8 m road's width at the
  # bottom row (z = 5.9 m); pseudo-count 3: a guessed shape, held less surely than 10 agreeing labels
  route_outdoor: {parametric: true, n: 3, horizon: 0.46, top_width: 0.02, bottom_width: 0.39, softness: 0.03}

datasets:
  kitti: {prepared: data/prepared/kitti, prior: data/priors/kitti.npy, input_size: [384, 1248], runs: runs,
          psv: {vertices: 30}}
  cityscapes: {prepared: data/prepared/cityscapes, prior: data/priors/cityscapes.npy, input_size: [512, 1024],
               runs: runs, psv: {vertices: 50, lr1: 0.001, decoder_lr: null, lr2: 0.0001}}
  indoor: {prepared: data/prepared/indoor, prior: data/priors/indoor.npy, input_size: [384, 512], runs: runs,
           psv: {vertices: 30}}
  # Deployment in the outdoor route world (no baseline drives it; README "Navigating a new world" lists what
  # was tried): the frames' 128x416 area-halved to 96x312, a mixture of 4 non-navigable colours in Net-I, no
  # edge-length term and a 2 px renderer temperature in Net-II (a notch down to a post's base), 800 steps.
  route_outdoor: {prepared: data/prepared/route_outdoor, prior: data/priors/route_outdoor.npy, input_size: [96, 312],
                  runs: runs, steps: 800, psv: {vertices: 50, nonnav_components: 4, render_tau: 2.0, edge_weight: 0.0}}

train:                        # psvnet/train.py: budget rule, validation split, monitoring
  # The paper: PSV-Net 15 epochs, batch 1 ("the same batch size 1" for PSV-Net and SNE-RoadSeg "to permit a
  # fair comparison"), Adam 1e-3 / 1e-4, Net-I frozen after epoch 3. The baselines follow their authors'
  # public recipes instead (model-spec section 4), each departure from train.common stated in its section;
  # `-S train.sne.batch_size=1` gives the paper's batch-1 SNE-RoadSeg. Validation: 20 % of the labelled
  # training frames, held out for every method (curves; model selection where the recipe selects).
  common: {steps: null, epochs: 15, batch_size: 1, seed: 0, label_seed: 0, device: cuda, num_workers: 4, monitor_frames: 8,
           val_fraction: 0.2, val_every: 500, bn_frames: 16, select: best_val}
  psv: {n_aux: 3, net1_base: 16, net1_levels: 4, decoder_kernel: 1, net2_base: 16, gcn_hidden: 192, gcn_blocks: 6,
        net2_input: normals, lr1: 0.001, decoder_lr: null, lr2: 0.0001, edge_weight: 0.02, freeze_net1_at: 0.2,
        gumbel_start: 1.0, gumbel_end: 0.5, sigma: 0.3, mc_samples: 2, kl_weight: 1.0, ce_weight: 1.0,
        lambda_ssim: 0.8, lambda_mse: 0.2, render_mode: polygon, render_tau: 1.0, render_band: 8.0,
        render_margin: 3.0}
  # "PSV-Net, ours" (method psvx): every train.psv value, then these departures, adopted on validation
  # (`psvnet departures`, evals/departures/; README "Departures"). The paper-faithful row stays `psv`.
  psvx: {prior_mode: barrier, barrier_weight: 0.8, barrier_floor: 0.0, barrier_dilate: 1, net2_barrier: true,
         barrier_colour: 0.03, lr1: 0.001, decoder_lr: null, lr2: 0.0001}   # the paper's rates (demo: tuned)
  # SNE-RoadSeg's recipe: ImageNet ResNet encoders (a local torchvision file: pretrained), batch 2, SGD 1e-3,
  # lr x 0.9 every 25 epochs, "converges within ~200 epochs", checkpoint chosen on validation.
  sne: {epochs: 200, batch_size: 2, depth: 152, pretrained: null, rgb_norm: imagenet, lr: 0.001, momentum: 0.9, weight_decay: 0.0005,
        lr_step_epochs: 25, lr_gamma: 0.9}    # pretrained: a local torchvision resnet152 file if you have one
  # OFF-Net's recipe: MiT-b2 from scratch (the released code loads no weights), batch 8, SGD 1e-3, 30 epochs,
  # checkpoint with the best validation F-score (ours: IoU; F = 2 IoU / (1 + IoU) per image).
  "off": {epochs: 30, batch_size: 8, variant: b2, embed_dim: 256, drop_path_rate: 0.1, rgb_norm: imagenet, lr: 0.001, momentum: 0.9,
          weight_decay: 0.0005, lr_step_epochs: 25, lr_gamma: 0.9}

evaluate: {split: test, head: null, fit: resize, threshold: 0.5, batch_size: 4, examples: 3, kitti_bev: true,
           device: cuda, data_source: real, diagnose: true}

# psvnet seeds: the PSV-Net rows at 0 % labels under several training seeds, paired bootstrap intervals
seeds: {methods: "psv,psvx", seeds: "0,1,2"}

report: {methods: [sne, "off", psv, psvx], fractions: [0.0, 0.01, 0.3, 1.0], curve_datasets: [kitti, cityscapes],
         domain_train: kitti, domain_test: orfd, ablation_datasets: [kitti, cityscapes], ablation_fraction: 0.0,
         ablation_reduction: pooled, qualitative_frames: 3, indoor_frames: 3, dataflow_split: test,
         dataflow_frame: null, dataflow_method: psv, dpi: 150, data_source: real}

speed: {repeats: 10, size: 384x1248, variants: paper}

planner:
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
    image_size: [375, 1242]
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
