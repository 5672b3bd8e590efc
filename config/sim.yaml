# The default configuration: the paper's flat-table experiment on the simulated DAQ card.
# `make run` and `irb6-hil run --config config/sim.yaml` use it. Nothing here touches hardware.
#
# controller, plant, stability, task and safety are copied from config/paper-flat.yaml (the lead's paper
# preset); change them there first and copy them here, or tune them here for your own runs.
# The drivers section is what an integrator changes: see config/socketcan.yaml (CAN with the
# simulated bus peer) and config/robot.yaml (the real robot PC) for the other backends.

controller:
  impedance:
    # The paper does not give M, B, K. M is the prototype's 0.05 N s^2/mm in SI; B and K are ten
    # times its 2 N s/mm and 1 N/mm: the force loop crosses over near kE / B (5 rad/s at 1e5 N/m),
    # slow enough for the 25 ms servo lag plus a sample of delay, and the adaptation converges at
    # about K a1 wp (5.5 rad/s). `irb6-hil check-config` shows the margins over the kE range below.
    mass_n_s2_per_m: [50.0, 50.0, 50.0]
    damping_n_s_per_m: [20000.0, 20000.0, 20000.0]
    stiffness_n_per_m: [10000.0, 10000.0, 10000.0]
  reference_model:
    zeta: 1.0
    omega_rad_per_s: 5.0
  contact:
    on_threshold_n: 2.0      # well above the sensor noise (0.1 N rms), low enough to react early
    off_threshold_n: 1.0
  force_filter:
    cutoff_hz: 40.0
    derivative_cutoff_hz: 15.0
  adaptation:
    law: paper
    f_sign: derived
    wp_per_s: 5.0            # paper: wp = 5
    paper:
      # The paper's gains read in mm/N units; in SI each is the printed number times 1e-3.
      a1: 1.1e-4             # paper: a1 = 0.11
      a2: 1.1e-5             # paper: a2 = 0.011
      b1: 2.0e-8             # paper: b1 = 2e-5
      b2: 5.0e-8             # paper: b2 = 5e-5
      c1: 1.0e-11            # paper: c1 = 1e-8
      c2: 1.0e-11            # paper: c2 = 1e-8
    bounds:
      f_offset_m: 0.05          # f may move 5 cm from f(0): room for a 3 degree ramp over 0.3 m
      kp_max_m_per_n: 1.0e-5
      kd_max_m_s_per_n: 1.0e-6

plant:
  servo:
    model: lag
    tau_s: 0.025             # [E] nominal velocity-loop lag of the IRb 6 servo
    delay_samples: 1
  environment:
    surface: flat
    height_m: 0.70           # a table the IRb 6 reaches with the tool pointing down
    stiffness_n_per_m: 1.0e5 # [E] wooden table, lower end of 1e5..1e6
    damping_n_s_per_m: 100.0
    friction_mu: 0.3         # [S] dry wood, kinetic
  sensor:
    noise_std_n: 0.1         # [E] JR3 filter output noise, 0.05-0.2 N rms
    full_scale_n: [100.0, 100.0, 200.0]
    lag_cutoff_hz: 125.0     # the loop reads JR3 filter2 (125 Hz cut-off at 8 kHz)
  seed: 1

stability:
  env_stiffness_min_n_per_m: 1.0e4
  env_stiffness_max_n_per_m: 2.0e5

task:
  start_position_m: [0.75, -0.15, 0.72]   # 20 mm above the table; the slide ends at y = +0.15
  force_setpoint_n: -40.0
  approach_speed_m_per_s: 0.020
  settle_s: 2.5
  slide_speed_m_per_s: 0.100
  slide_distance_m: 0.3

safety:
  # Boxes around the task: the table top is at z = 0.70 m and the tool starts 20 mm above it.
  # The commanded position lies below the surface by about F / K while pushing, hence its floor.
  workspace_measured:
    min_m: [0.50, -0.30, 0.66]
    max_m: [1.00, 0.30, 1.10]
  workspace_commanded:
    min_m: [0.50, -0.30, 0.60]
    max_m: [1.00, 0.30, 1.10]
  # Not from paper-flat.yaml: the task holds the hand axis at -90 deg, the very end of its [H]
  # range, so the default margin trips at the start pose (tests/runtime/test_cycle_backends.py
  # sets the same). On the robot check the real axis-4 range instead (config/robot.yaml).
  joint_limit_margin_rad: 0.0

drivers:
  # Backend names from the driver registry: sim-daq, jr3-mock, jr3, can, socketcan (or a plug-in
  # installed under the entry-point group irb6_hil.drivers).
  force_sensor: sim-daq      # the JR3's +-10 V analog outputs through the card's A/D converter
  actuator: sim-daq          # motor velocity setpoints through the card's D/A, encoder counters
  sensor:
    full_scale: [100.0, 100.0, 200.0, 5.0, 5.0, 5.0]  # [S] JR3 example: N, N, N, N m, N m, N m
    axis_signs: [1, 1, 1, 1, 1, 1]                      # handedness of the sensor mounting
    stale_after_reads: 2     # reads without new data before the sample is STALE
  sim:
    force_noise_std_n: 0.1   # [E] sensor noise on Fx, Fy, Fz (N rms)
    moment_noise_std_nm: 0.005
    seed: 7
  sim_daq:
    adc_bits: 16             # 12, 14 or 16
    adc_range_v: 10.0        # A/D input range +-V
    adc_noise_v: 0.001       # [E] A/D input noise (V rms)
    sensor_volts_full_scale: 10.0  # [S] JR3 analog outputs: +-10 V at +- full scale
    dac_bits: 16
    dac_range_v: 10.0
    dac_full_scale_rad_s: 330.0    # [E] motor speed at +10 V (servo amplifier gain)
    counter_bits: 24         # encoder counter width (the driver unwraps it)
  jr3:
    filter: 2                # as plant.sensor.lag_cutoff_hz: filter2, 125 Hz (used by jr3-mock)
