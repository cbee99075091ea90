# Vehicle profile of the synthetic SUV's production recording (pipeline/synth/production.py), schema v2:
# docs/contracts.md. Two sources per drive: the CAN log (powertrain + radar bus, boot clock) and the INS export
# (its own clock, offset estimated from the yaw rate both carry). Sensor noise levels are in the DBC's signal comments.
name: synthetic-suv-production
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
time_zone: UTC               # ASC header dates
buses: {powertrain: [0, can0], radar: [1, can1]}   # channel as BLF/ASC/TRC (0-based) and candump (interface) name it
default_bus: powertrain      # the radar bus reuses IDs 304 and 500 with other content
transmitted: false           # the ADAS computer's own frames (ADAS_Cmd, the pedal interceptor's Pedal_Status) are not the car's
messages:
  SAS_Status:   {checksum: {algorithm: crc8_sae_j1850, signal: SAS_Checksum}, counter: {signal: SAS_Counter}}
  ESC_Dynamics: {checksum: {algorithm: crc8_sae_j1850, signal: ESC_Checksum}, counter: {signal: ESC_Counter}}
  Pedal_Status: {checksum: {algorithm: additive_id_len, signal: Pedal_Checksum}, counter: {signal: Pedal_Counter}}
  Brake_Status: {checksum: {algorithm: additive_id_len, signal: Brake_Checksum}, counter: {signal: Brake_Counter}}
sources:
  can: {kind: can}
  ins:
    kind: table
    match: "*_ins.csv"
    time: {column: "Time (UTC s)", scale: 1.0}
    # Estimated, reported in report.json: the INS's yaw rate (clockwise positive) against the ESC's (counter-
    # clockwise). Not speed: wheel speeds lead the true speed by tyre slip, 50-75 ms on this car (docs/contracts.md).
    clock_offset: auto
    align: {column: "AngRateZ (deg/s)", with: {signals: [ESC_Dynamics.YawRate], scale: -1.0}}
channels:
  x:   {source: ins, transform: geodetic_east,  columns: ["Latitude (deg)", "Longitude (deg)"], max_age: 0.1}
  y:   {source: ins, transform: geodetic_north, columns: ["Latitude (deg)", "Longitude (deg)"], max_age: 0.1}
  yaw: {source: ins, transform: compass_heading_deg, columns: ["Heading (deg)"], max_age: 0.1}   # clockwise from north, [-180, 180)
  vx:  {source: ins, columns: ["VelForward (m/s)"], max_age: 0.1}
  vy:  {source: ins, columns: ["VelLateral (m/s)"], scale: -1.0, max_age: 0.1}                  # the INS's lateral is positive to the right
  yaw_rate: {signals: [ESC_Dynamics.YawRate], scale: 0.017453292519943295, max_age: 0.05}
  steer: {transform: sum, signals: [SAS_Status.SteeringAngle, SAS_Status.SteeringFraction], scale: 0.017453292519943295, max_age: 0.05}
  pedal: {transform: pedal_from_throttle_brake, signals: [Pedal_Status.Throttle, Brake_Status.BrakePressure],
          params: {throttle_full: 100.0, brake_full: 100.0}, max_age: 0.05}
