# fc-companion run, profile "px4": a real PX4 (or PX4 SITL) in OFFBOARD.
# PX4 wants setpoints streaming before the switch to OFFBOARD (COM_OF_LOSS_T, default 1 s) and
# applies COM_OBL_RC_ACT when they stop. SET_ACTUATOR_CONTROL_TARGET was removed from PX4: the
# torque output mode is refused here.
profile_name: px4
link:
  connect: udpin:0.0.0.0:14540       # PX4 SITL API port; a companion on a serial port: /dev/ttyS2,921600
  source_system: 1
  source_component: 191
  target_system: 0
  target_component: 1
  state_source: auto
loop:
  rate_hz: 100
output:
  mode: attitude
  hover_thrust: 0.5
  hover_thrust_param: MPC_THR_HOVER   # read from PX4; a wrong hover thrust climbs or sinks
profile:
  autopilot: px4
  allowed_outputs: [attitude, rates]
mission:
  on_ground: takeoff
  on_airborne: refuse               # a restart never takes over an airborne vehicle (exit 3): a pilot decides
  takeoff_by: autopilot
  takeoff_alt_m: 2.5
  on_complete: land
failsafe:
  action: hold
  after_link_loss: hold
  on_signal: hold
trajectory:
  kind: hover
  duration_s: 20.0
  hover:
    pos_m: [0.0, 0.0, 2.5]
controller:
  kind: mpfismc_bl
  mass_kg: 1.5                        # set to your airframe (PX4 x500: ~2.0 kg)
  inertia_kg_m2: [0.03, 0.03, 0.05]
  limits:
    thrust_max_n: 30.0
    tilt_max_rad: 0.5
  # PX4's attitude loop as the outer loop sees it, derived at start-up from its own parameters
  # (fc_companion/autopilots/px4.py; where it cannot, identify's conservative guess, said so), logged
  # before arming with every figure's source; `--with` an identify fragment overrides it
  inner_loop:
    from_autopilot: true
  design:
    rule: separation        # the outer loop chosen for that model (control/inner_loop); refuses to arm below its margins
    predict: true           # flown on the state predicted over the inner loop's and the link's delay
