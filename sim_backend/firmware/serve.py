"""`wukong-gcs sim serve URL`: the emulated firmware on a real link, paced against the host clock.

One thread: read what arrived, run the slow periods that are due at the speed-up, write what
the firmware produced, wait for input or the next period. SIGINT and SIGTERM stop it cleanly
(the endpoint is closed, the parameter file is already saved at each change).
"""

from __future__ import annotations

import signal
import sys
import threading
from collections.abc import Callable

from sim_backend.clock import Pacer
from sim_backend.firmware.endpoints import open_endpoint, wait_readable
from sim_backend.firmware.runtime import Firmware


def serve(url: str, firmware: Firmware, speedup: float = 1.0,
          stop: threading.Event | None = None, duration_s: float | None = None,
          on_ready: Callable[[], None] | None = None, handle_signals: bool = True) -> int:
    if speedup <= 0:
        raise ValueError(f"--speedup must be positive, got {speedup}")
    stop = stop if stop is not None else threading.Event()
    endpoint = open_endpoint(url)
    previous = {}
    if handle_signals and threading.current_thread() is threading.main_thread():
        for sig in (signal.SIGINT, signal.SIGTERM):
            previous[sig] = signal.signal(sig, lambda *_: stop.set())
    if on_ready is not None:
        on_ready()
    v = firmware.vehicle
    start_ns = v.t_ns
    pacer = Pacer(speedup, start_ns)
    try:
        while not stop.is_set():
            data = endpoint.read()
            if data:
                firmware.receive(data)
            for _ in range(pacer.due(v.t_ns)):  # slips rather than spiral when behind
                firmware.step()
            for packet in firmware.take_packets():
                endpoint.write(packet)
            if duration_s is not None and (v.t_ns - start_ns) * 1e-9 >= duration_s:
                break
            wait_readable([endpoint], min(pacer.idle_s(), 0.01))
    finally:
        endpoint.close()
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    print("sim serve: stopped", file=sys.stderr)
    return 0
