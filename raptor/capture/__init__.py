"""Serial captures: record every byte that crosses a port (MCAP), read it back, replay it.

See docs/capture.md. Modules: :mod:`format` (the file layout), :mod:`recorder` (a transport tap
that writes it), :mod:`reader` (reads it back, tolerating a damaged tail), :mod:`replay` (a
transport that serves a capture to the real drivers and checks what they send).
"""
