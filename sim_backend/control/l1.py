"""L1 guidance (Park et al. 2004, as PX4's ECL_L1_Pos_Controller) and the Ackermann steering law.

Paper, section 5.1: a_d = 4 zeta^2 u^2 sin(eps1 + eps2) / d_L1 and d_L1 = zeta T_L1^2 u / pi.
The second formula is not dimensionally a length (m s); PX4, which the paper follows, uses
d_L1 = zeta T_L1 u / pi, and so do we. The steering law theta = pi/2 - atan(u^2 / (a_d L_c)) is
atan(a_d L_c / u^2) for a_d > 0; we use the atan form, which keeps the sign for left turns.
"""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True)
class L1Output:
    lateral_accel: float  # m/s^2, positive turns right
    eta: float  # rad, angle from the velocity to the L1 point
    l1_distance: float  # m
    desired_course: float  # rad, bearing of the L1 point from the vehicle
    crosstrack: float  # m, positive right of the path


def _cross(ax: float, ay: float, bx: float, by: float) -> float:
    return ax * by - ay * bx


class L1Guidance:
    def __init__(self, damping: float = 0.75, period: float = 5.0) -> None:
        self.damping = damping
        self.period = period

    @property
    def ratio(self) -> float:
        return self.damping * self.period / math.pi

    def update(self, pos: tuple[float, float], vel: tuple[float, float],
               wp_a: tuple[float, float], wp_b: tuple[float, float]) -> L1Output:
        """Track the segment A->B. Positions and velocity are (north, east)."""
        speed = max(math.hypot(vel[0], vel[1]), 0.1)
        k_l1 = 4.0 * self.damping**2
        l1 = max(self.ratio * speed, 0.3)
        abn, abe = wp_b[0] - wp_a[0], wp_b[1] - wp_a[1]
        ab_len = math.hypot(abn, abe)
        if ab_len < 1e-6:
            abn, abe, ab_len = wp_b[0] - pos[0], wp_b[1] - pos[1], 1.0
        abn, abe = abn / ab_len, abe / ab_len
        apn, ape = pos[0] - wp_a[0], pos[1] - wp_a[1]
        along = apn * abn + ape * abe
        xtrack = _cross(apn, ape, abn, abe)
        dist_a = math.hypot(apn, ape)
        if dist_a > l1 and along < 0.0 and along / max(dist_a, 1e-6) < -0.7071:
            # Far behind A: head for A first.
            tn, te = -apn / dist_a, -ape / dist_a
            eta = math.atan2(_cross(vel[0], vel[1], tn, te), vel[0] * tn + vel[1] * te)
        else:
            eta2 = math.atan2(_cross(vel[0], vel[1], abn, abe), vel[0] * abn + vel[1] * abe)
            sine_eta1 = max(min(xtrack / l1, 0.7071), -0.7071)
            eta = math.asin(sine_eta1) + eta2
        eta = max(min(eta, math.pi / 2), -math.pi / 2)
        accel = k_l1 * speed * speed / l1 * math.sin(eta)
        course = math.atan2(vel[1], vel[0]) if math.hypot(*vel) > 0.1 else math.atan2(abe, abn)
        return L1Output(accel, eta, l1, course + eta, -xtrack)


def ackermann_steering(lateral_accel: float, speed: float, wheelbase: float,
                       max_angle: float) -> float:
    """Front steering angle for a lateral acceleration at a speed (positive steers right)."""
    u2 = max(speed * speed, 0.05)
    angle = math.atan(lateral_accel * wheelbase / u2)
    return max(min(angle, max_angle), -max_angle)
