# Vehicle profile of the synthetic SUV (pipeline.synth), schema: docs/contracts.md.
# Sensor noise levels are in the DBC's signal comments.
name: synthetic-suv
longitudinal: pedal          # signed pedal in [-1, 1]: throttle + (Pedal_Status.Throttle), brake - (Brake_Status.BrakePressure)
steer_is: steering_wheel
vehicle:                     # the synthetic SUV (pipeline/synth/vehicle.py VehicleParams; tests check they agree)
  mass: 2100.0
  lf: 1.35
  lr: 1.55
  iz: 3900.0
  h_cg: 0.68
  track: 1.62
  steering_ratio: 16.0
  steer_range: [-8.32, 8.32]         # [rad] steering wheel: ratio x the road wheel's 0.52 rad
  longitudinal_range: [-1.0, 1.0]
gap: 0.1
reference: {lat: 43.8171, lon: 125.3235}   # the simulator's local origin: ingest x/y = simulator x/y
channels:
  x:   {transform: geodetic_east,  signals: [INS_Position.Latitude, INS_Position.Longitude], max_age: 0.1}
  y:   {transform: geodetic_north, signals: [INS_Position.Latitude, INS_Position.Longitude], max_age: 0.1}
  yaw: {transform: compass_heading_deg, signals: [INS_Heading.Heading], max_age: 0.1}
  vx:  {signals: [INS_Velocity.VelForward], max_age: 0.1}
  vy:  {signals: [INS_Velocity.VelLateral], scale: 1.0, max_age: 0.1}
  yaw_rate: {signals: [ESC_Dynamics.YawRate], scale: 0.017453292519943295, max_age: 0.05}
  steer: {signals: [SAS_Status.SteeringWheelAngle], scale: 0.017453292519943295, max_age: 0.05}
  pedal: {transform: pedal_from_throttle_brake, signals: [Pedal_Status.Throttle, Brake_Status.BrakePressure],
          params: {throttle_full: 100.0, brake_full: 100.0}, max_age: 0.05}
