"""Facts about a smooth rest-to-rest move, for whoever plans one (alm's lead-in and lead-out, the
replay's move to the start posture).

The quintic from rest to rest (10 s^3 - 15 s^4 + 6 s^5 of the way at s = t / T: position, velocity
and acceleration matched at both ends) peaks at s = 1/2 with speed 15/8 = 1.875 times the mean
speed of the move (distance / T). Other smooth profiles peak close to it (alm's quartic B-spline
lead-in: about 1.9)."""

from __future__ import annotations

PEAK_TO_MEAN_SPEED = 1.875  # the rest-to-rest quintic's peak speed / its mean speed (15/8)
