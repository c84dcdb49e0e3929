"""Serial port discovery: Pixhawk-family boards recognised by their USB ids, as QGroundControl
auto-connects a board plugged into USB."""

from __future__ import annotations

from dataclasses import dataclass

from serial.tools import list_ports

# (vendor id, product id or None for any) of flight controllers' USB CDC ports.
PIXHAWK_USB_IDS: tuple[tuple[int, int | None, str], ...] = (
    (0x26AC, None, "PX4 / 3D Robotics"),
    (0x3162, None, "Holybro Pixhawk"),
    (0x2DAE, None, "CubePilot"),
    (0x3163, None, "CUAV"),
    (0x1209, 0x5740, "ArduPilot ChibiOS"),
    (0x1209, 0x5741, "ArduPilot ChibiOS bootloader"),
    (0x0483, 0x5740, "STM32 virtual COM (flight controller)"),
)


@dataclass(frozen=True)
class SerialPortInfo:
    device: str
    description: str
    vid: int | None
    pid: int | None
    board: str | None  # the recognised flight controller family, or None

    @property
    def is_pixhawk(self) -> bool:
        return self.board is not None


def board_for(vid: int | None, pid: int | None) -> str | None:
    for v, p, name in PIXHAWK_USB_IDS:
        if vid == v and (p is None or pid == p):
            return name
    return None


def list_serial_ports() -> list[SerialPortInfo]:
    out = []
    for port in list_ports.comports():
        out.append(SerialPortInfo(port.device, port.description or "", port.vid, port.pid,
                                  board_for(port.vid, port.pid)))
    return sorted(out, key=lambda p: (not p.is_pixhawk, p.device))


def auto_url(baud: int = 921600) -> str | None:
    """The URL of the first recognised flight controller, or None."""
    for port in list_serial_ports():
        if port.is_pixhawk:
            return f"{port.device},{baud}"
    return None
