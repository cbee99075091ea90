"""FrameBatch: the columns of a python-can Message survive from_messages -> take/concat -> to_messages."""

from __future__ import annotations

import numpy as np

from pipeline.readers.frames import FrameBatch, concat, frame_differences, from_messages, to_messages
from tests.helpers.reader_fixtures import mixed_messages


def _same_message(a, b) -> bool:
    return (
        a.timestamp == b.timestamp
        and a.arbitration_id == b.arbitration_id
        and a.is_extended_id == b.is_extended_id
        and a.is_remote_frame == b.is_remote_frame
        and a.is_error_frame == b.is_error_frame
        and a.channel == b.channel
        and type(a.channel) is type(b.channel)
        and a.dlc == b.dlc
        and bytes(a.data) == bytes(b.data)
        and a.is_fd == b.is_fd
        and a.is_rx == b.is_rx
        and a.bitrate_switch == b.bitrate_switch
        and a.error_state_indicator == b.error_state_indicator
    )


def test_from_messages_keeps_every_column_and_to_messages_inverts_it():
    msgs = mixed_messages(400, seed=1, channels=(0, 1, "can0", None))
    batch = from_messages(msgs)
    assert len(batch) == 400
    assert set(batch.channels) == {0, 1, "can0", None} and len(batch.channels) == 4
    assert batch.data.shape[1] == 64  # CAN FD payloads widen the batch
    for m, back in zip(msgs, to_messages(batch)):
        assert _same_message(m, back), (m, back)
    # the columns against the messages, one by one
    assert np.array_equal(batch.is_rx, [m.is_rx for m in msgs])
    assert np.array_equal(batch.is_fd, [m.is_fd for m in msgs])
    assert np.array_equal(batch.bitrate_switch, [m.bitrate_switch for m in msgs])
    assert np.array_equal(batch.error_state_indicator, [m.error_state_indicator for m in msgs])
    assert np.array_equal(batch.dlc, [m.dlc for m in msgs])
    assert np.array_equal(batch.length, [m.dlc if m.is_remote_frame else len(m.data) for m in msgs])
    assert list(batch.channel_values()) == [m.channel for m in msgs]


def test_channel_lookup_is_exact():
    msgs = mixed_messages(50, seed=2, channels=(0, "0", "can0"))
    batch = from_messages(msgs)
    for value in (0, "0", "can0"):
        assert np.array_equal(batch.on_channel(value), [m.channel == value and type(m.channel) is type(value) for m in msgs])
    assert not batch.on_channel(1).any() and batch.channel_code(1) is None


def test_take_and_concat_keep_the_columns_and_merge_channel_tables():
    msgs = mixed_messages(300, seed=3, channels=(0, 1, 2))
    whole = from_messages(msgs)
    # chunks built separately have their own channel tables (first-appearance order differs)
    parts = [from_messages(msgs[a : a + 37]) for a in range(0, 300, 37)]
    assert any(p.channels != whole.channels for p in parts) or len({p.channels for p in parts}) > 1
    assert frame_differences(concat(parts), whole) == []
    assert frame_differences(concat(list(whole.chunks(50))), whole) == []
    idx = np.flatnonzero(whole.is_fd)
    sub = whole.take(idx)
    assert frame_differences(sub, from_messages([msgs[i] for i in idx])) == []
    mask = whole.on_channel(2)
    assert frame_differences(whole.take(mask), from_messages([m for m in msgs if m.channel == 2])) == []


def test_frame_differences_finds_each_column():
    msgs = mixed_messages(20, seed=4)
    a = from_messages(msgs)
    assert frame_differences(a, a) == []
    for name in ("is_rx", "is_fd", "is_extended", "bitrate_switch"):
        col = getattr(a, name).copy()
        col[5] = ~col[5]
        b = FrameBatch(**{**a.columns(), name: col}, channels=a.channels)
        assert frame_differences(a, b) == [f"frame 5: {name} {a.columns()[name][5]} vs {col[5]}"]
    b = FrameBatch(**a.columns(), channels=tuple(str(c) for c in a.channels))
    assert frame_differences(a, b)  # 0 is not "0"


def test_old_positional_construction_still_works():
    b = FrameBatch(np.zeros(2), np.array([1, 2], np.uint32), np.array([8, 8], np.int16), np.zeros((2, 8), np.uint8), *(np.zeros(2, bool),) * 3)
    assert b.is_rx.all() and not b.is_fd.any() and list(b.channel_values()) == [None, None] and list(b.dlc) == [8, 8]
