# The real robot PC: CANopen CiA 402 drives on can0 and the JR3 PCI receiver. Change, at least:
#   drivers.can.channel / bitrate / node_ids / eds_file   your CAN adapter, bus speed, drive ids and
#                                                         the vendor's EDS (or DCF) of the drives
#   drivers.can.counts_per_rev                            if the drives' position unit is not the
#                                                         encoder count of robot.motors
#   drivers.jr3.pci.pci_address                           `lspci -D -d 1762:` shows it
#   drivers.sensor.full_scale / axis_signs                your sensor's calibration and mounting
# and install drivers/socketcan/80-can0.network (or run drivers/socketcan/bring-up.sh can0) and
# drivers/jr3/90-jr3.rules. The daemon comes up idle; nothing moves before an explicit start.
#
# controller, task and safety are copied from config/paper-flat.yaml; plant.servo is the servo model the
# stability check assumes on the real robot (identify yours and put it here).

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
  # The paper task holds the hand axis at -90 deg, the end of its [H] range: with the default
  # joint_limit_margin_rad it trips at the start pose. Measure your axis-4 range (robot.joints)
  # rather than setting the margin to 0 here.

drivers:
  force_sensor: jr3          # the JR3 PCI receiver's DSP memory, mapped from sysfs
  actuator: can              # CiA 402 drives on python-can (interface and channel below)
  sensor:
    full_scale: [100.0, 100.0, 200.0, 5.0, 5.0, 5.0]  # requested; the DSP may clamp, the driver
                                                       # uses what it reads back
    axis_signs: [1, 1, 1, 1, 1, 1]                      # check against a known load
    stale_after_reads: 2
    range_factor: 1.0        # beyond full scale the sample is OUT_OF_RANGE
  jr3:
    filter: 2                # 125 Hz cut-off, the paper's loop rate is 120 Hz
    offset_set: 0
    tare_at_start: true      # reset offsets at start-up: start with the tool unloaded
    startup_timeout_s: 5.0
    command_timeout_s: 0.5
    pci:
      pci_address: "0000:03:00.0"    # CHANGE: lspci -D -d 1762:
      resource: resource0
      sensor_channel: 0      # input of a multi-sensor receiver
      sensor_block_offset_bytes: 0x10000   # [S] comedi jr3_pci.h layout
      channel_stride_bytes: 0x80000        # [S]
      word_stride_bytes: 4                 # [S] 16-bit words on 32-bit PCI boundaries
  can:
    interface: socketcan
    channel: can0            # CHANGE: your adapter (can0 via drivers/socketcan/80-can0.network)
    bitrate: 1000000         # 1 Mbit/s: 5 drives + sensor at 120 Hz load it about 21 %
                             # (benchmarks/results_drivers.md)
    node_ids: [1, 2, 3, 4, 5]          # CHANGE: node id per motor, axis order
    eds_file: /etc/irb6-hil/irb6-axis-drive.eds   # CHANGE: the vendor's EDS of your drives
    pdo_setup: configure     # or verify, if the mapping is stored in the drives
    sdo_timeout_s: 0.3
    startup_timeout_s: 5.0
    heartbeat_producer_ms: 100
    heartbeat_timeout_s: 0.35
    feedback_timeout_s: 0.002          # TPDOs answer within ~1 ms of SYNC at 1 Mbit/s
    feedback_missing_cycles: 3
    enable_timeout_s: 0.5
    clock: monotonic
    error_frames_tolerated: 0
