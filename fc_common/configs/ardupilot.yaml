# fc-companion run, profile "ardupilot": ArduPilot Copter in GUIDED_NOGPS (mode 20).
# SET_ATTITUDE_TARGET thrust is a climb rate unless GUID_OPTIONS bit 3 (8) is set: the daemon sets
# it when allow_thrust_option is true and refuses to fly otherwise. Hover thrust from MOT_THST_HOVER
# (measured on ArduPilot SITL: about 0.36). ArduPilot needs the mode before arming; thrust has no
# effect for ~2.5 s after arming (spool-up).
profile_name: ardupilot
link:
  connect: udpin:0.0.0.0:14550
  source_system: 245                   # our own sysid: the GCS failsafe counts its heartbeats (set_params)
  source_component: 191
  target_system: 0
  target_component: 1
  state_source: attitude_position     # ArduPilot streams ATTITUDE_QUATERNION and LOCAL_POSITION_NED
loop:
  rate_hz: 50
output:
  mode: attitude
  hover_thrust: 0.36
  hover_thrust_param: MOT_THST_HOVER
profile:
  autopilot: ardupilot
  guided_mode: 20                     # GUIDED_NOGPS
  hold_mode: 2                        # ALT_HOLD
  land_mode: 9                        # LAND
  allow_thrust_option: true
  # the autopilot hands back on its own when the companion dies: its GCS failsafe counts our
  # heartbeats (MAV_GCS_SYSID = our sysid; SYSID_MYGCS before ArduPilot 4.7) and LANDs (FS_GCS_ENABLE
  # 5) FS_GCS_TIMEOUT (5 s) after the last one. Set and read back at start, put back at the end.
  set_params:
    - {name: MAV_GCS_SYSID, value: 245, alt_names: [SYSID_MYGCS]}
    - {name: FS_GCS_ENABLE, value: 5}
  allowed_outputs: [attitude, rates]
mission:
  on_ground: takeoff
  on_airborne: refuse               # a restart never takes over an airborne vehicle (exit 3): a pilot decides
  takeoff_by: controller              # in GUIDED_NOGPS the climb is flown by our controller
  takeoff_alt_m: 2.0
  climb_delay_s: 3.0                  # thrust has no effect for ~2.5 s after arming (ARMING_DELAY 2 s + MOT_SPOOL_TIME)
  pre_stream_s: 0.5
  engage_timeout_s: 5.0
  on_complete: land
failsafe:
  action: land
  after_link_loss: hold
  on_signal: land
trajectory:
  kind: hover
  duration_s: 20.0
  hover:
    pos_m: [0.0, 0.0, 2.0]
controller:
  kind: mpfismc_bl
  mass_kg: 1.5
  inertia_kg_m2: [0.03, 0.03, 0.05]
  limits:
    thrust_max_n: 30.0
    tilt_max_rad: 0.5
  # ArduPilot's attitude loop as the outer loop sees it, derived at start-up from its own parameters
  # (ATC_INPUT_TC, ATC_ANG_*_P, ATC_RAT_*, ATC_ACCEL_*_MAX, ATC_RATE_FF_ENAB, INS_GYRO_FILTER,
  # SCHED_LOOP_RATE, ANGLE_MAX: fc_companion/autopilots/ardupilot.py, its airframe assumptions stated
  # there), logged before arming with every figure's source; `--with` an identify fragment overrides it
  inner_loop:
    from_autopilot: true
  design:
    rule: separation        # the outer loop chosen for that model (control/inner_loop); refuses to arm below its margins
    predict: true           # flown on the state predicted over the inner loop's and the link's delay
