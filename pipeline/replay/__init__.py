"""Replay CAN logs onto a python-can bus and evaluate models on the frame stream.

bus: the sender, the receiver thread and the bus handles (`run_replay`);
stream: the frames received put on the 20 ms grid as they arrive, with the batch gridder (`GridStream`);
scoring: the evaluation windows scored as the grid rows arrive, equal to batch evaluate (`WindowScorer`, `StreamWindow`);
stage: the replay stage (`replay_logs` and its summary);
config: its one config, params.yaml `replay:` (`ReplayConfig`).
"""

from pipeline.replay.bus import messages_from_batch, open_bus, paced, run_replay
from pipeline.replay.config import ReplayConfig
from pipeline.replay.stage import can_logs, replay_logs

__all__ = ["ReplayConfig", "can_logs", "messages_from_batch", "open_bus", "paced", "replay_logs", "run_replay"]
