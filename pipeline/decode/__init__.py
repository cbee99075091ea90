"""Decoding CAN frames with a DBC, as pure functions over a `FrameBatch`.

The DBC is read with cantools and its signal definitions (start bit, length, byte order, sign,
float, scale, offset, multiplexing) are compiled once into a `DecodePlan`, together with the
profile's rules per message (bus, transmitted, checksum, counter). A message is keyed on
(frame ID, extended flag): an extended frame never decodes as the standard message of the same
number. Screening and decoding work on any batch: a whole log, a chunk of it, or the chunk a
streaming listener just received (pass the previous `ScreenState` on); the answer does not
depend on the chunking.

Modules and their public names:
    plan        the DBC compiled into a plan: load_dbc, compile_plan, DecodePlan, MessagePlan, SignalPlan,
                NOT_AVAILABLE (value-table names that mean no value)
    screening   which frames are kept, and why not: screen_frames, FrameScreen (batches cut so a time's
                frames are judged together), final_prefix, implausible, order_screen, bad_timestamps,
                Screened, ScreenState, BusConflict, StuckClock, REASONS, WARNINGS, CODE, OK, MAX_TIMESTAMP
    signals     a signal's raw and physical values out of the payloads: raw_values, physical_values,
                payload_words, word_cache
    checksums   the checksum algorithms a profile may name (CHECKSUMS) and counter_skips
    messages    decoding a batch: decode_frames -> MessageSamples per message
"""
