"""The programs: each ``raptor`` subcommand's wiring, in a module named after it.

A program reads its options and config, builds what the rooms below it need from the rooms
beside them — ``raptor run`` builds the Zenoh link (:mod:`raptor.link`) and the capture recorder
(:mod:`raptor.capture`) and hands them to the runtime, which imports neither — runs it, and
turns errors into exit codes. Nothing imports a program but :mod:`raptor.cli`.
"""
