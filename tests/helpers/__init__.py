"""Test helpers, imported as `tests.helpers.<module>` (pytest puts the repository root on sys.path).

drive      a known drive (smooth functions of time) encoded into real CAN logs with the fixture DBC
can_logs   a known kinematic drive as candump/BLF logs with its own DBC, and the faults real buses have
ingested   ingested Parquet logs of exact constant-turn-rate arcs, with closed-form oracle predictors
reader_fixtures  mixed frames (buses, directions, FD, extended IDs) written in every log format
"""
