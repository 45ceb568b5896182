"""Damping (admittance) control, Eqs. (1)-(2)."""

from jaxcollab import spatial
from jaxcollab.params import DampingParams


def tcp_twist(p: DampingParams, R_base_tool, h_ext, xdot_ref_tool, xdot_ref_base):
    """Twist the TCP should follow, in the base frame, Eqs. (1)-(2).

    ``xdot = blockdiag(R, R) (B^-1 h_ext + xdot*_tool) + xdot*_base``; the base-frame
    reference is our extension (what the paper's simulations plot, docs/method.md §2).

    Args:
        p: damping ``B`` (6,) [N s/m, N m s/rad].
        R_base_tool: TCP orientation in B.
        h_ext: operator's wrench at the TCP, tool frame [N, N m].
        xdot_ref_tool, xdot_ref_base: reference twists [m/s, rad/s].
    """
    return spatial.twist_to_base(R_base_tool, h_ext / p.B + xdot_ref_tool) + xdot_ref_base
