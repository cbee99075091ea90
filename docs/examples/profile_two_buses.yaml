# A car logged on two buses in one file (channel 0 = chassis, channel 1 = the ADAS bus carrying the INS), the
# logger's own transmitted frames beside the received ones, and a rolling counter checked on the ESC message.
# One source (the CAN log): every log file is a drive. Written against tests/fixtures/ingest/car.dbc;
# tests/ingest/test_ingest_drives.py ingests a two-bus log with it.
name: example-two-buses
longitudinal: pedal
steer_is: steering_wheel
vehicle: {steering_ratio: 15.0}
gap: 0.1
reference: first_fix
time_zone: Europe/Berlin     # the IANA zone the ASC logger wrote its header date in (default UTC)
buses:                       # bus name -> the channel(s) as the readers report them
  chassis: [0, can0]         #   BLF/ASC/TRC channel 1 is 0 here; candump gives the interface name
  adas: [1, can1]
default_bus: chassis         # every message without its own bus: comes from here; its frames elsewhere: other_bus
transmitted: false           # direction tx frames (the logger's own) are rejected as `transmitted`
messages:
  INS_Position: {bus: adas}
  INS_Heading:  {bus: adas}
  INS_Velocity: {bus: adas}
  ESC_Dynamics: {counter: {signal: ESC_Counter}}      # a frame that skips a count: counter_skip
channels:
  x:   {transform: geodetic_east,  signals: [INS_Position.Latitude, INS_Position.Longitude], max_age: 0.1}
  y:   {transform: geodetic_north, signals: [INS_Position.Latitude, INS_Position.Longitude], max_age: 0.1}
  yaw: {transform: compass_heading_deg, signals: [INS_Heading.Heading], max_age: 0.1}
  vx:  {signals: [INS_Velocity.VelForward], max_age: 0.1}
  vy:  {signals: [INS_Velocity.VelLateral], max_age: 0.1}
  yaw_rate: {signals: [ESC_Dynamics.YawRate], scale: 0.017453292519943295, max_age: 0.05}
  steer: {signals: [SAS_Status.SteeringWheelAngle], scale: 0.017453292519943295, max_age: 0.05}
  pedal: {transform: pedal_from_throttle_brake, signals: [Pedal_Status.Throttle, Brake_Status.BrakePressure],
          params: {throttle_full: 100.0, brake_full: 100.0}, max_age: 0.05}
