"""Non-deep comparison models, each a `ddk.predictor.Predictor` with a module-level `load`.

- `edmdc`: EDMD with control on a fixed dictionary (state + polynomial/RBF lift), pykoop fit.
- `physics`: dynamic single-track (bicycle) model with linear tyres, least-squares fit.
- `constant`: constant velocity and yaw rate (the floor).

The registry kinds "edmdc", "physics", "constant_velocity" (ddk.registry) point here;
`pipeline.baselines` reads episodes and fits them by name.
"""
