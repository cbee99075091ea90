"""Putting decoded samples on the 20 ms grid: one implementation shared by batch ingest and the stream.

Modules and their public names:
    points      which grid points a series covers, and where it has gaps: candidates, GridRows, Series
    resample    the grid itself (grid) and the per-channel resamplers a profile may name (RESAMPLERS)
    gridding    screening, decoding and resampling a chunk at a time onto the grid: Gridder (table logs),
                CanGridder (CAN logs with their table sources), GridStats, channel_at_samples, TimeBaseError
"""
