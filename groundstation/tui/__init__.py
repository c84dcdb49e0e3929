"""The operator's terminal UI (textual): status, vehicle, map, plots, mission, messages.

`service.py` owns the Session and all I/O in a thread of its own; the widgets only receive
snapshots (attributes down) and post requests (messages up).
"""
