"""Test helpers, imported as `tests.helpers.<module>` (pytest puts the repository root on sys.path).

drive      a known drive (smooth functions of time) encoded into real CAN logs with the fixture DBC
can_logs   a known kinematic drive as candump/BLF logs with its own DBC, and the faults real buses have
ingested   ingested Parquet logs of exact constant-turn-rate arcs, with closed-form oracle predictors
reader_fixtures  mixed frames (buses, directions, FD, extended IDs) written in every log format
csv_drive  the `drive` as a CSV export and the profile that maps its columns
models     tiny real (untrained) model folders of every Koopman variant
synth_logs the synthetic SUV's clean recording per `synth` key, a message's signals decoded from its BLF
cli        the real CLI in-process, and the two outcome classes of bad input (clean error, counted rejects)
"""
