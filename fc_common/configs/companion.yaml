# fc-companion run, profile "sim": the bundled SITL (fc-sim), PX4 mode encoding.
# Controller gains, bounds, horizons and membership functions default to the paper's values
# (the same as configs/paper.yaml's controller section); override any of them under controller:.
profile_name: sim
link:
  connect: udpin:127.0.0.1:14540     # PX4 SITL API/offboard port
  source_system: 1
  source_component: 191              # MAV_COMP_ID_ONBOARD_COMPUTER
  target_system: 0                   # learn from the autopilot's heartbeat
  target_component: 1
  heartbeat_timeout_s: 3.0
  state_source: auto                 # ODOMETRY when streamed, else ATTITUDE_QUATERNION + LOCAL_POSITION_NED
loop:
  rate_hz: 100
  lockstep: false
output:
  mode: attitude                     # attitude | rates | torque (torque: bundled sim only)
  hover_thrust: 0.5                  # used until MPC_THR_HOVER is read from the sim
  hover_thrust_param: MPC_THR_HOVER
profile:
  autopilot: px4
  allowed_outputs: [attitude, rates, torque, position]
mission:
  on_ground: takeoff
  on_airborne: engage               # the bundled sim starts some scenarios airborne (the paper's): engage in the air
  takeoff_by: autopilot
  takeoff_alt_m: 1.0
  pre_stream_s: 0.5
  on_complete: land
failsafe:
  stale_state_s: 0.2
  stale_grace_s: 0.5
  action: hold
  after_link_loss: hold
  on_signal: hold
trajectory:
  kind: paper
  duration_s: 50.0
controller:
  kind: mpfismc_bl
