"""Shape models of the tentacle's centerline: the affine-curvature model and the cubic.

Conventions (see docs/shape-and-metrics.md): SI units; the tentacle at rest lies along +y
from its root at the origin; positive curvature bends it toward -x. The *root frame* has
``alpha(0) = 0``; the *lab frame* is the root frame rotated counter-clockwise by the servo's
base angle (adding ``base_angle`` to ``alpha`` is the same rotation).

Affine curvature (the paper's equations (1)-(3)): ``c(s) = q1 + q2*s`` over the normalised
arc length ``s`` in [0, 1], ``alpha(s) = base_angle + q1*s + q2*s**2/2``,
``x(s) = -L int_0^s sin(alpha)``, ``y(s) = +L int_0^s cos(alpha)``. We integrate the complex
exponential ``exp(i*alpha)`` with the Euler-Maclaurin corrected trapezoid rule (the end
derivatives of ``exp(i*alpha)`` are known in closed form because alpha is quadratic) on
steps short enough that the first dropped term is ~1e-14: exact to rounding for every
``q`` (the Fresnel closed form loses digits as ``q2 -> 0``; this does not care), and fast
(a compiled numba kernel, a rotation recurrence instead of most cos/sin calls).

Cubic (the paper's polynomial fit): ``x(y) = c1*y + c2*y**2 + c3*y**3`` in the root frame,
``c1`` dimensionless, ``c2`` in 1/m, ``c3`` in 1/m**2; points are placed at arc length
``s*L`` along the curve (the tip is at arc length ``L``, not at ``y = L``).


The package, one job a module (import everything from ``estimators.shape`` itself):

- ``inputs``: the argument checks (a ValueError naming what is wrong), the root/lab rotation;
- ``kernel``: the compiled numba integrator of ``exp(i alpha)`` for the affine model;
- ``affine``: the affine-curvature model's centerline and tip;
- ``polynomial``: the cubic's centerline and tip (points at their arc length);
- ``fit``: ``fit_affine`` (Levenberg-Marquardt) and ``fit_polynomial`` (least squares);
- ``motion``: the body over time, displacement fields and tip positions in either frame.

Importing this package loads only numpy (never torch); numba is imported, and the kernel
compiled or loaded from numba's on-disk cache, on the first affine computation.
"""

from __future__ import annotations

from estimators.shape.affine import affine_centerline, affine_tip
from estimators.shape.fit import fit_affine, fit_polynomial
from estimators.shape.inputs import Frame, Model, as_finite, check_length
from estimators.shape.motion import lateral_displacement, tip_positions, tip_range
from estimators.shape.polynomial import polynomial_centerline, polynomial_tip

# isort: split
# Package-internal helpers that estimators.fields and tests/estimators/test_shape.py have
# always imported from here (the explicit ``as`` marks them re-exported, not unused).
from estimators.shape.inputs import _broadcast_angle as _broadcast_angle
from estimators.shape.inputs import _check_coords as _check_coords
from estimators.shape.inputs import _check_q as _check_q
from estimators.shape.kernel import _affine_points as _affine_points
from estimators.shape.polynomial import _poly_slope as _poly_slope
from estimators.shape.polynomial import _poly_y_at_arc as _poly_y_at_arc

__all__ = [
    "Frame",
    "Model",
    "affine_centerline",
    "affine_tip",
    "as_finite",
    "check_length",
    "fit_affine",
    "fit_polynomial",
    "lateral_displacement",
    "polynomial_centerline",
    "polynomial_tip",
    "tip_positions",
    "tip_range",
]
