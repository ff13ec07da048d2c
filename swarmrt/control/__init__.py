"""Pure control math: no I/O, no clocks, no transport.

Nothing under ``swarmrt.control`` imports zenoh, rerun, typer or touches the file system.
All functions work on plain Python floats (one robot at a time), which is both the fastest form
in CPython for 3- and 5-vectors and the form that crosses the bus unchanged.
"""
