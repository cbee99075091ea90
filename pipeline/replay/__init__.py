"""Replay CAN logs onto a python-can bus and evaluate models on the frame stream.

bus: the sender, the receiver thread and the bus handles (`run_replay`);
stage: the replay stage (`replay_logs`, its settings and summary).
"""

from pipeline.replay.bus import ReplayConfig, messages_from_batch, open_bus, paced, run_replay
from pipeline.replay.stage import ReplaySettings, find_logs, replay_logs

__all__ = ["ReplayConfig", "ReplaySettings", "find_logs", "messages_from_batch", "open_bus", "paced", "replay_logs", "run_replay"]
