# A car with two sources per drive: its CAN log (yaw rate, steering, pedals) and a GNSS/INS pose export (CSV) on
# the INS's own clock. Each drive is a folder holding both files (docs/contracts.md "Drives and sources"):
#   logs/<drive>/<anything>.blf      the CAN source (every CAN log no table source claims)
#   logs/<drive>/<anything>_ins.csv  the ins source (match below)
# Written against tests/fixtures/ingest/car.dbc; tests/ingest/test_ingest_drives.py ingests a drive with it.
name: example-can-and-pose-csv
longitudinal: pedal
steer_is: steering_wheel
vehicle: {steering_ratio: 15.0}      # add mass, lf, lr, steer_range, ... for the physics baseline and tracking
gap: 0.1
reference: first_fix                 # x/y: metres east/north of the first INS fix
sources:
  can: {kind: can}
  ins:
    kind: table
    match: "*_ins.csv"
    time: {column: "Time (s)", scale: 1.0}   # seconds = scale * column, on the INS's clock
    # The INS clock is not the CAN logger's: estimate the offset by cross-correlating the INS yaw rate with the
    # ESC's (report.json gives it, with the correlation). Same sign here; a clockwise-positive INS needs
    # with: {signals: [ESC_Dynamics.YawRate], scale: -1.0}. Align on a rate both measure at the same instant:
    # wheel speeds lead the true speed by tyre slip. A known offset: clock_offset: <seconds>.
    clock_offset: auto
    align: {column: "AngRateZ (deg/s)", with: yaw_rate}
channels:
  x:   {source: ins, transform: geodetic_east,  columns: [Lat, Lon], max_age: 0.1}
  y:   {source: ins, transform: geodetic_north, columns: [Lat, Lon], max_age: 0.1}
  yaw: {source: ins, transform: compass_heading_deg, columns: [Heading], max_age: 0.1}   # clockwise from north [deg]
  vx:  {source: ins, columns: [VelForward], max_age: 0.1}
  vy:  {source: ins, columns: [VelLateral], max_age: 0.1}     # scale: -1.0 if the INS counts it positive to the right
  yaw_rate: {signals: [ESC_Dynamics.YawRate], scale: 0.017453292519943295, max_age: 0.05}
  steer: {signals: [SAS_Status.SteeringWheelAngle], scale: 0.017453292519943295, max_age: 0.05}
  pedal: {transform: pedal_from_throttle_brake, signals: [Pedal_Status.Throttle, Brake_Status.BrakePressure],
          params: {throttle_full: 100.0, brake_full: 100.0}, max_age: 0.05}
