"""`wukong-gcs sim serve URL`: the emulated firmware on a real link, paced against the host clock.

One thread: read what arrived, run the slow periods that are due at the speed-up, write what
the firmware produced, wait for input or the next period. SIGINT and SIGTERM stop it cleanly
(the transport is closed, the parameter file is already saved at each change).
"""

from __future__ import annotations

import signal
import sys
import threading
import time
from collections.abc import Callable

from sim_backend.firmware.runtime import Firmware
from sim_backend.firmware.transports import open_transport, wait_readable
from sim_backend.vehicle import SLOW_NS

MAX_CATCH_UP = 25  # slow periods run back to back at most, before I/O is served again


def serve(url: str, firmware: Firmware, speedup: float = 1.0,
          stop: threading.Event | None = None, duration_s: float | None = None,
          on_ready: Callable[[], None] | None = None, handle_signals: bool = True) -> int:
    if speedup <= 0:
        raise ValueError(f"--speedup must be positive, got {speedup}")
    stop = stop if stop is not None else threading.Event()
    transport = open_transport(url)
    previous = {}
    if handle_signals and threading.current_thread() is threading.main_thread():
        for sig in (signal.SIGINT, signal.SIGTERM):
            previous[sig] = signal.signal(sig, lambda *_: stop.set())
    if on_ready is not None:
        on_ready()
    v = firmware.vehicle
    wall0, sim0 = time.monotonic(), v.t_ns
    start_ns = v.t_ns
    period = SLOW_NS * 1e-9 / speedup
    try:
        while not stop.is_set():
            data = transport.read()
            if data:
                firmware.receive(data)
            target = sim0 + int((time.monotonic() - wall0) * speedup * 1e9)
            due = (target - v.t_ns) // SLOW_NS
            for _ in range(int(min(due, MAX_CATCH_UP))):
                firmware.step()
            if due > MAX_CATCH_UP:  # the host cannot keep up: slip instead of spiralling
                wall0, sim0 = time.monotonic(), v.t_ns
            for packet in firmware.take_packets():
                transport.write(packet)
            if duration_s is not None and (v.t_ns - start_ns) * 1e-9 >= duration_s:
                break
            wait_readable([transport], max(0.0, min(period, 0.01)))
    finally:
        transport.close()
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    print("sim serve: stopped", file=sys.stderr)
    return 0
