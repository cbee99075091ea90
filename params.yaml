# A section per stage; why: docs/tuning.md.
models:
  koopman: [ddk, ddk_paper, wddk, deepedmd, lran]  # ddk train --variant NAME
  baselines: [edmdc, physics, constant_velocity] # ddk baseline NAME

# The data's stages; `ddk init` writes it.
pipeline:
  synth: [suv]              # [suv]: synthetic SUV logs
  can: [can]                # [can] (CAN logs) | []
  csv: []                   # [csv] (ingest.dbc: null) | []
  track: [suv]              # [suv] | [identified] (fitted) | []

synth:
  seed: 7
  episodes: 20
  duration_s: 260           # [s] per episode
  format: blf               # blf | asc | log | trc
  dt_sim: 0.002             # [s] RK4; splits 20 ms evenly
  workers: 2                # 1 = in-process
  recording: production     # production | clean
  ins_rate_hz: 50           # [Hz] INS export rate
  ins_lever_arm: [-1.4, 0.3]  # [m] INS fwd/left
  lever_arm_declared: true  # in profile
  vy_estimator: true        # vy lagged, biased
  vx_scale_error: 0.01      # tyre radius
  yaw_rate_bias: 0.003      # [rad/s] gyro bias
  excitation: 0.0           # [m/s^2] steer steps
  limit_drives: 0.0         # [m/s^2] each 4th drive

ingest:
  logs: data/synth/logs     # a folder of logs or one file
  dbc: data/synth/suv_production.dbc   # null for CSV logs
  profile: data/synth/suv_production_profile.yaml
  out: data/ingested
  workers: 2                # 1 = in-process
  executor: local           # local | dask
  dask_address: null        # null = a local cluster
  backjump_s: 1.0           # a larger jump back: new segment
  allow_truncated: false    # truncated BLF: keep what reads
  on_bad_log: fail          # fail | skip (in report.json)

episodes:
  seed: 11
  split: {by: log, fractions: {train: 0.7, val: 0.15, test: 0.15}, block_s: 120.0, guard_s: null}  # log | time | pinned
  min_speed: 0.0            # [m/s] trim standstill (0 = off)
  standstill_s: 2.0
  min_length_s: 12.0        # shorter runs dropped (counted)
  pose_horizon: 80          # steps the pose scale spans
  pose_stride: null         # null = pose_horizon // 4
  window_steps: 500         # evaluation windows of 10 s
  window_stride: 250
  history_rows: 4           # rows before a window (c <= 5)
  offsets: {dx: 2.0, dy: 2.0, dpsi_deg: 20.0}  # origin offsets [m, m, deg]
  zero_centred: [vy, yaw_rate, steer]  # centre 0
  sensor_biases: true

model:                      # m, n come from the data
  K: 16                     # latent size (paper)
  c: 1                      # past frames into the encoder
  encoder_hidden: [64, 128] # paper
  decoder_hidden: [128, 64, 64]  # paper
  activation: elu
  stable: true              # false: the paper's free C, P, R
  max_radius: 0.99999       # bound on |mu|
  init_radius: [0.85, 0.9999]  # initial |mu| range
  init_angle_max: 0.02      # [rad/step]
  init_b_std: 0.01
  readout: modes            # paper | residual | modes
  state_dynamics: coupled   # diagonal (paper) | coupled
  canonical_frame: false    # predict in the state's own frame
  pose: auto                # auto | kinematic | latent (paper)
  input_lag_s: [0.06, 0.1]  # [s] steer, pedal lag
  coordinates: auto         # velocities | curvature | auto
  curvature_below_minutes: 30.0  # [min] auto
  coordinate_speed: 25.0    # [m/s]
  coordinate_vx_weight: 2.0

train:
  seeds: [0]                # first: models/<name>, rest seeds/<k>
  p: 500                    # the 10 s horizon
  loss_stride: 20           # score every 20th step
  loss_head: true           # and steps 1 .. stride-1
  pose_scale: true
  batch_size: 128
  lr: 3.0e-3
  lr_schedule: cosine       # exponential | cosine
  lr_final: 0.01            # cosine: fraction of lr at the end
  lr_decay: 1.0             # exponential only
  epochs: 150               # a step budget
  steps_per_epoch: 50
  max_minutes: 0            # wall-clock cap; 0 = none
  val_windows: 1024
  patience: 30              # epochs without improvement
  min_delta: 0.0            # relative gain resetting patience
  grad_clip: 1.0            # 0 = off
  threads: 1                # 0 = torch's default
  alpha_r: 50.0             # reconstruction weight
  alpha_l: 1.0
  alpha_mr: 1.0
  alpha_l2: 1.0e-6
  horizon_gamma: 1.5        # L_mr step weight i^-gamma; 0 = paper
  offsets: {dx: 2.0, dy: 2.0, dpsi_deg: 20.0}  # as episodes.offsets
  vehicle_frame: true
  device: auto              # auto | cpu | cuda
  physics_start_minutes: 0.0  # [min] less: bicycle start
  physics_weight: 0.0       # pull to it
  physics_steer_gain: 0.0   # + bicycle data, steer x
  members: 4                # less data: ddk = mean of 4 trainings
  members_below_minutes: 30.0  # [min]
  variants:                 # overrides per variant
    wddk: {epochs: 50}
    deepedmd: {epochs: 50}
    lran: {epochs: 50}

evaluate:
  split: test               # val | test
  horizons: [100, 200, 500] # steps: 2, 4, 10 s
  batch_size: 64
  subsystem: true           # score <model>-subsystem too
  latent_pose: true         # and <model>-latent_pose
  plot_windows: 3
  plots: true
  bootstrap: {resamples: 2000, level: 0.95, seed: 0}  # window intervals

report: {}

export:
  formats: []              # [onnx, fmu] of models/ddk

track:
  horizons: [30, 40]        # N_p = N_c (paper Table IX)
  controllers: [ddk, ltv, pure_pursuit]
  output: linearised        # linearised | least_squares | paper
  pose: kinematic           # kinematic | latent
  compare_outputs: true     # other outputs, pose
  readout_iterations: 1     # passes per step
  readout_nominal: hold     # hold | plan
  error_profile: 0.0        # error profile weight (0 = off)
  readout_windows: 2000
  readout_ridge: 1.0e-8
  readout_horizon: 0        # 0 = the MPC horizon
  input_gain: learned
  anchor: false             # offset-free read-out
  observer: 0.03            # velocity-drift gain (0 = off)
  control_bounds: actuator  # actuator | normalised (mpc.u_*)
  mpc:                      # both MPCs (normalised); N_p: horizons
    q: [1000.0, 1000.0, 100.0, 10.0, 1.0, 1.0]  # x, y, yaw, vx, vy, yaw_rate
    r: [3.0, 1.0]           # steer, pedal increments
    rho: 10.0               # slack (paper)
    u_min: [-1.0, -1.0]
    u_max: [1.0, 1.0]
    du_min: [-0.5, -0.5]
    du_max: [0.5, 0.5]
    eps_max: 100.0
    eps_abs: 1.0e-5         # osqp tolerance
    eps_rel: 1.0e-5
    max_iter: 4000
    polish: false
    solver: daqp            # daqp | osqp
  references: 2             # windows of the test split
  reference_s: 30.0
  reference_smoothing_s: 0.5  # [s] SG; 0 = raw
  hand_made: true           # plus the two-bend course
  dt_sim: 0.002             # plant step [s]
  pure_pursuit:
    k_d: 0.2                # L_d = k_d vx (paper)
    l_min: 2.0
    kp: 0.5                 # speed loop gain
    ki: 0.1
  seed: 0
  workers: 2                # 1 = in-process

baselines:                  # key = models/<key>
  edmdc:                    # [s, monomials(s), 1] (pykoop)
    lift: polynomial        # state | polynomial | rbf
    order: 2
    constant: true
    alpha: 1.0e-3           # Tikhonov
    window_steps: 80
    window_stride: 40
    frames_per_window: 2
    offsets: {dx: 2.0, dy: 2.0, dpsi_deg: 20.0}
    window_seed: 13
  physics:                  # bicycle; car from profile
    geometry: true          # the profile's lf, lr (else free)
    v_min: 1.0              # below: quasi-static lateral state
    fit_min_speed: 3.0
    substeps: 4
    refine: true            # simulation-error polish (0.2 s)
    pose_scale: true        # = train's
  constant_velocity: {}

replay:
  interface: virtual        # any python-can interface
  channel: null             # null on virtual: a private channel
  speed: 0                  # x real time; 0 = at once
  clock: log                # log | bus (receive times, speed 1)
  queue_size: 65536         # virtual bus blocks while full
  horizons: [100, 200, 500] # as evaluate.horizons
  window_stride: 250        # without --episodes
  first_row: 4
  chunk_frames: 512
  backjump_s: 1.0           # as ingest.backjump_s
  drain_timeout_s: 2.0
  subsystem: true           # as evaluate.subsystem
