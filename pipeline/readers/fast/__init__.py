"""Vectorised CAN log readers: the file's bytes -> `FrameBatch` columns with numpy, no Python object per frame.

Each reader gives exactly the frames python-can's reader gives (tests/readers check
it frame for frame on every fixture and on random bytes), and it never guesses:

- candump `.log`: lines in the form candump -L and python-can write,
  `(<seconds>) <interface> <id>#<payload>[ R|T]`, with the CAN FD `##<flags>` and
  remote `R[<dlc>]` forms, are parsed in bulk. Any other line (extra whitespace,
  odd tokens, non-ASCII, garbage) goes through python-can's own line parser, one
  line at a time, in its place: the same frame, the same skip, or the same error
  at the same line number. `ReadStats.lines_by_python_can` counts them.
- BLF: the reader walks the file's objects like python-can does, decompresses each
  log container, and parses the objects inside in bulk: CAN_MESSAGE,
  CAN_MESSAGE2, CAN_FD_MESSAGE, CAN_FD_MESSAGE_64 and CAN_ERROR_EXT (every CAN
  object python-can reads). Objects of other types (LIN, Ethernet, markers,
  statistics...) are not frames for python-can either: they are counted in
  `ReadStats.skipped_objects`, and so are foreign top-level objects between the
  containers. A damaged log container (a 16-byte container header with a type other
  than 10, or a compression method other than 0 and 2) is a `LogFormatError` on both
  paths, where python-can skips it and loses its frames
  (`pipeline.readers.can_log.blf_container_problem`). Anything off the
  well-formed path (a broken object chain, an object too small for its type,
  an unknown header version, a file
  header python-can would reject) hands the file over to python-can from the
  frame reached (`ReadStats.fallback` says why), so the error, or the frames,
  are python-can's. One difference: an object of size 0 inside a container makes
  python-can loop forever; here it is a `LogFormatError`.

Timestamps are computed as python-can computes them, bit for bit (BLF: the
object's 10 us or 1 ns ticks, exactly divided, plus the header's start).

Modules: `text` (byte tables and column parsers over text), `candump` (the .log reader, `candump_chunks`), `blf` (the
BLF reader, `blf_chunks`); their parse blocks are `blf.BLF_BLOCK` and `candump.TEXT_BLOCK`. Each is registered for its
suffix in `pipeline.readers.registry.READERS` (`Reader.fast`), where `iter_can_log` finds it.
"""
