"""Planar rigid-link chain in a fluid: the twin's mechanics, integrated by a numba kernel.

Coordinates are the links' absolute angles ``phi_j`` (rad, paper frame: 0 along +y, positive
toward -x). Link 0 is the servo's clamp at angle ``beta(t)``; the root joint spring ties link 1
to it, so the servo drives the chain only through that spring and its damper.

Energy and forces (Lagrange's equations, derived in docs/twin-calibration.md):

- body kinetic energy ``1/2 sum_j m_j |r_j'|^2 + I_j phi_j'^2`` (link centroid ``r_j``);
- potential added mass of a cylinder moving normal to its axis, ``1/2 m_a,j v_n,j^2`` plus
  its rotary part (the same d^2 profile as the body, so it sits at the same centroid);
- joint springs ``k_j`` from the local bending stiffness ``E*pi*d^4/64`` over the link length;
- internal (material) damping on the joint rates: either constant-ratio modal damping (the
  default: an elastomer's loss factor is nearly flat in frequency, so every mode of the bare
  structure gets the same ratio) or Kelvin-Voigt ``c_j ~ k_j`` (ratio growing with frequency);
- Morison quadratic drag on the normal velocity (2 Gauss points per link) and skin friction on
  the tangential velocity.

A fixed-step RK4 integrates ``M(phi) phi'' = Q - h``; the step is chosen by the caller from the
linearised system's fastest eigenvalue so that RK4 stays stable and accurate. The kernels are
compiled without ``fastmath`` on purpose: it is ~8 % faster but lets LLVM reorder floating
point differently per CPU, and the twin promises the same numbers for the same seed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import scipy.linalg
from numba import njit
from numpy.typing import ArrayLike, NDArray


@dataclass(frozen=True)
class Chain:
    """Per-link constants of the discretised tentacle (all SI, n links root to tip)."""

    lengths: NDArray[np.float64]  # (n,) link lengths, m
    centroid: NDArray[np.float64]  # (n,) centroid distance from the link's root end, m
    mass: NDArray[np.float64]  # (n,) body mass, kg
    inertia: NDArray[np.float64]  # (n,) body inertia about the centroid, kg m^2
    added_mass: NDArray[np.float64]  # (n,) normal added mass, kg
    added_inertia: NDArray[np.float64]  # (n,) rotary added inertia, kg m^2
    stiffness: NDArray[np.float64]  # (n,) joint spring at each link's root end, N m/rad
    damping: NDArray[np.float64]  # (n, n) joint damping matrix on the joint rates, N m s/rad
    gauss_sigma: NDArray[np.float64]  # (n, 2) drag quadrature points along each link, m
    drag_coef: NDArray[np.float64]  # (n, 2) 1/2 rho Cd d w (N s^2/m^2 per point)
    friction_coef: NDArray[np.float64]  # (n, 2) 1/2 rho Cf pi d w

    @property
    def n(self) -> int:
        return int(self.lengths.shape[0])

    @property
    def lever(self) -> NDArray[np.float64]:
        """``a[j, i]``: lever of angle i on link j's centroid (l_i for i<j, centroid for i=j)."""
        n = self.n
        a = np.tril(np.broadcast_to(self.lengths, (n, n)), k=-1).copy()
        a[np.arange(n), np.arange(n)] = self.centroid
        return a

    def linear_mass_matrix(self) -> NDArray[np.float64]:
        """Mass matrix (with added mass) about the straight rest shape."""
        a = self.lever
        return a.T @ np.diag(self.mass + self.added_mass) @ a + np.diag(
            self.inertia + self.added_inertia
        )

    def linear_stiffness_matrix(self) -> NDArray[np.float64]:
        """Joint springs in absolute angles: V = 1/2 sum k_j (phi_j - phi_{j-1})^2, phi_0 = 0."""
        d = _joint_map(self.n)
        return d.T @ np.diag(self.stiffness) @ d

    def linear_damping_matrix(self) -> NDArray[np.float64]:
        """Internal damping in absolute angles (the joint matrix mapped by theta = D phi)."""
        d = _joint_map(self.n)
        return d.T @ self.damping @ d


def _joint_map(n: int) -> NDArray[np.float64]:
    """D with theta = D phi (phi_0 = the clamp, taken as 0)."""
    return np.eye(n) - np.eye(n, k=-1)


def _damping_matrix(
    lengths: NDArray[np.float64],
    centroid: NDArray[np.float64],
    mass: NDArray[np.float64],
    inertia: NDArray[np.float64],
    stiffness: NDArray[np.float64],
    ratio: float,
    model: str,
) -> NDArray[np.float64]:
    """Joint damping matrix (n, n) giving the bare structure (no fluid) modal ratio ``ratio``.

    ``modal``: C = M Phi diag(2 zeta w) Phi^T M in absolute angles (Phi mass-normalised), mapped
    to joint rates; every mode gets ``ratio``. ``kelvin-voigt``: c_j = (2 zeta / w_1) k_j, the
    first mode gets ``ratio`` and mode k about ``ratio * w_k / w_1``.
    """
    n = lengths.shape[0]
    a = np.tril(np.broadcast_to(lengths, (n, n)), k=-1).copy()
    a[np.arange(n), np.arange(n)] = centroid
    m = a.T @ np.diag(mass) @ a + np.diag(inertia)
    d = _joint_map(n)
    k = d.T @ np.diag(stiffness) @ d
    w2, phi = scipy.linalg.eigh(k, m)
    w = np.sqrt(w2)
    if model == "kelvin-voigt":
        return np.diag(2.0 * ratio / w[0] * stiffness)
    if model != "modal":
        raise ValueError(f"damping_model must be 'modal' or 'kelvin-voigt', got {model!r}")
    c_phi = m @ phi @ np.diag(2.0 * ratio * w) @ phi.T @ m
    dinv = np.linalg.inv(d)
    c = dinv.T @ c_phi @ dinv
    return 0.5 * (c + c.T)


def diameter(s_m: ArrayLike, length_m: float, root_m: float, tip_m: float) -> NDArray[np.float64]:
    """Linear taper from the root diameter to the tip diameter."""
    return root_m + (tip_m - root_m) * np.asarray(s_m) / length_m


def build_chain(
    *,
    n_links: int,
    length_m: float,
    root_diameter_m: float,
    tip_diameter_m: float,
    density_kg_m3: float,
    youngs_modulus_pa: float,
    damping_ratio: float,
    fluid_density_kg_m3: float,
    drag_coefficient: float,
    added_mass_coefficient: float,
    friction_coefficient: float,
    damping_model: str = "modal",
    root_stiffness_factor: float = 1.0,
) -> Chain:
    """Discretise the tapered rod into ``n_links`` rigid links (exact integrals of the taper)."""
    if n_links < 2:
        raise ValueError(f"n_links must be >= 2, got {n_links}")
    link = length_m / n_links
    lengths = np.full(n_links, link)
    # Gauss-Legendre with 8 points integrates the d^2 and d^4 polynomials of a linear taper exactly.
    xg, wg = np.polynomial.legendre.leggauss(8)
    sig = 0.5 * link * (xg + 1.0)
    w = 0.5 * link * wg
    starts = np.arange(n_links) * link
    d = diameter(starts[:, None] + sig[None, :], length_m, root_diameter_m, tip_diameter_m)
    area = 0.25 * math.pi * d**2
    lin_mass = density_kg_m3 * area  # kg/m along each link
    mass = lin_mass @ w
    centroid = (lin_mass * sig) @ w / mass
    second = (lin_mass * (sig[None, :] - centroid[:, None]) ** 2) @ w
    # Cross-sections' own rotary inertia (rho * I_area) adds to the lengthwise term.
    section = density_kg_m3 * (math.pi * d**4 / 64.0) @ w
    inertia = second + section
    ca_ratio = added_mass_coefficient * fluid_density_kg_m3 / density_kg_m3
    added_mass = ca_ratio * mass
    added_inertia = ca_ratio * second
    # Joint j sits at the root end of link j. Hencky bar-chain: interior springs EI/link, the
    # clamp spring 2EI/link (the first link's root half has no joint below it).
    ei = (
        youngs_modulus_pa
        * math.pi
        * diameter(starts, length_m, root_diameter_m, tip_diameter_m) ** 4
        / 64.0
    )
    stiffness = ei / link
    stiffness[0] *= 2.0 * root_stiffness_factor  # < 1: a root weakened by the sensing voids
    damping = _damping_matrix(
        lengths, centroid, mass, inertia, stiffness, damping_ratio, damping_model
    )
    # Drag quadrature: 2-point Gauss per link (the normal velocity is linear along a link).
    x2 = np.array([-1.0, 1.0]) / math.sqrt(3.0)
    gs = 0.5 * link * (x2 + 1.0)
    gw = np.full(2, 0.5 * link)
    dg = diameter(starts[:, None] + gs[None, :], length_m, root_diameter_m, tip_diameter_m)
    drag_coef = 0.5 * fluid_density_kg_m3 * drag_coefficient * dg * gw[None, :]
    friction_coef = 0.5 * fluid_density_kg_m3 * friction_coefficient * math.pi * dg * gw[None, :]
    return Chain(
        lengths=lengths,
        centroid=centroid,
        mass=mass,
        inertia=inertia,
        added_mass=added_mass,
        added_inertia=added_inertia,
        stiffness=stiffness,
        damping=damping,
        gauss_sigma=np.broadcast_to(gs, (n_links, 2)).copy(),
        drag_coef=drag_coef,
        friction_coef=friction_coef,
    )


@njit(cache=True)
def _rhs(
    phi,
    dphi,
    beta,
    dbeta,
    a,
    bmat,
    diag_inertia,
    madd,
    k,
    c,
    gsig,
    cd,
    cf,
    lengths,
    flow,
    out,
    work,
):
    """Angular accelerations into ``out``; returns the axial (-y) fluid force (thrust, N).

    ``flow`` (m/s) is a uniform stream along +y, root to tip: what the tentacles of a body
    swimming toward -y at that speed meet. Drag and skin friction see the velocity relative
    to it; the reactive (added-mass) force is still water's (Lighthill's convective terms
    are left out: docs/twin-calibration.md, "The swimming robot").

    ``work`` is an (n+10, n) scratch array so the kernel allocates nothing per call.
    """
    n = phi.shape[0]
    cphi = work[n + 4]
    sphi = work[n + 5]
    for i in range(n):
        cphi[i] = math.cos(phi[i])
        sphi[i] = math.sin(phi[i])
    m = work[:n]
    rhs = work[n]
    v = work[n + 1]
    u = work[n + 2]
    w = work[n + 3]
    # cos/sin of angle differences: cij = cos(phi_i - phi_j), sij = sin(phi_i - phi_j)
    for i in range(n):
        for kk in range(n):
            cik = cphi[i] * cphi[kk] + sphi[i] * sphi[kk]
            m[i, kk] = bmat[i, kk] * cik
        m[i, i] += diag_inertia[i]
    # Added-mass velocities per link: normal v_j, tangential-like u_j and
    # w_j = sum_k gdot_jk dphi_k.
    for j in range(n):
        vj = 0.0
        uj = 0.0
        wj = 0.0
        for kk in range(j + 1):
            ckj = cphi[kk] * cphi[j] + sphi[kk] * sphi[j]
            skj = sphi[kk] * cphi[j] - cphi[kk] * sphi[j]
            vj += a[j, kk] * ckj * dphi[kk]
            uj += a[j, kk] * skj * dphi[kk]
            wj -= a[j, kk] * skj * (dphi[kk] - dphi[j]) * dphi[kk]
        v[j] = vj
        u[j] = uj
        w[j] = wj
    # Added-mass part of M, G^T diag(madd) G with g_ji = a_ji cos(phi_i - phi_j), in O(n^2):
    # for links j beyond max(i, k) the levers are l_i, l_k and the cosine products expand into
    # suffix sums of madd_j cos^2, cos*sin, sin^2 of phi_j.
    scc = work[n + 6]
    scs = work[n + 7]
    sss = work[n + 8]
    acc_cc = 0.0
    acc_cs = 0.0
    acc_ss = 0.0
    for j in range(n - 1, -1, -1):
        scc[j] = acc_cc  # sums over links strictly beyond j
        scs[j] = acc_cs
        sss[j] = acc_ss
        acc_cc += madd[j] * cphi[j] * cphi[j]
        acc_cs += madd[j] * cphi[j] * sphi[j]
        acc_ss += madd[j] * sphi[j] * sphi[j]
    for i in range(n):
        for kk in range(i + 1):
            # kk <= i: the link j = i carries its own centroid lever.
            cki = cphi[kk] * cphi[i] + sphi[kk] * sphi[i]
            term = madd[i] * a[i, i] * a[i, kk] * cki
            beyond = (
                cphi[i] * cphi[kk] * scc[i]
                + (cphi[i] * sphi[kk] + sphi[i] * cphi[kk]) * scs[i]
                + sphi[i] * sphi[kk] * sss[i]
            )
            term += lengths[i] * lengths[kk] * beyond
            m[i, kk] += term
            if kk != i:
                m[kk, i] += term
    # Right-hand side Q - h.
    for i in range(n):
        h = 0.0
        for kk in range(n):
            sik = sphi[i] * cphi[kk] - cphi[i] * sphi[kk]
            h += bmat[i, kk] * sik * dphi[kk] * dphi[kk]
        rhs[i] = -h
    for j in range(n):
        mj = madd[j]
        for i in range(j + 1):
            gji = a[j, i] * (cphi[i] * cphi[j] + sphi[i] * sphi[j])
            sij = sphi[i] * cphi[j] - cphi[i] * sphi[j]
            rhs[i] -= mj * (w[j] * gji + v[j] * a[j, i] * sij * dphi[j])
        rhs[j] += mj * v[j] * u[j]
    # Joint springs and dampers (joint 0 ties link 0 to the clamp at beta); torque tau_j acts
    # +on link j-1 and -on link j.
    rate = work[n + 9]
    prev = beta
    dprev = dbeta
    for j in range(n):
        rate[j] = dphi[j] - dprev
        dprev = dphi[j]
    for j in range(n):
        tau = k[j] * (phi[j] - prev)
        for i in range(n):
            tau += c[j, i] * rate[i]
        rhs[j] -= tau
        if j > 0:
            rhs[j - 1] += tau
        prev = phi[j]
    # Morison drag (normal) and skin friction (tangential) at the Gauss points. The tangential
    # velocity and the normal velocity of the link's root end are shared by its points.
    thrust = 0.0
    for j in range(n):
        vroot = 0.0
        vt = 0.0
        for i in range(j):
            cij = cphi[i] * cphi[j] + sphi[i] * sphi[j]
            sji = sphi[j] * cphi[i] - cphi[j] * sphi[i]
            vroot += lengths[i] * cij * dphi[i]
            vt += lengths[i] * sji * dphi[i]
        # The stream (0, flow) in the link's normal n = (-cos, -sin) and tangent e = (-sin, cos).
        vn_flow = -flow * sphi[j]
        vt -= flow * cphi[j]
        fn_sum = 0.0
        ft_sum = 0.0
        for p in range(2):
            sigma = gsig[j, p]
            vn = vroot + sigma * dphi[j] - vn_flow
            fn = -cd[j, p] * abs(vn) * vn
            fn_sum += fn
            ft_sum -= cf[j, p] * abs(vt) * vt
            rhs[j] += fn * sigma
        if j > 0:
            for i in range(j):
                cij = cphi[i] * cphi[j] + sphi[i] * sphi[j]
                sji = sphi[j] * cphi[i] - cphi[j] * sphi[i]
                rhs[i] += (fn_sum * cij + ft_sum * sji) * lengths[i]
        # Force vector fn*n + ft*e with n = (-cos, -sin), e = (-sin, cos); thrust = -F_y.
        thrust -= -fn_sum * sphi[j] + ft_sum * cphi[j]
    # Cholesky solve of the small SPD mass matrix, in place (LAPACK's call overhead dominates
    # at this size, so a plain loop inside the kernel is faster).
    for i in range(n):
        for jj in range(i + 1):
            s = m[i, jj]
            for kk in range(jj):
                s -= m[i, kk] * m[jj, kk]
            if i == jj:
                m[i, i] = math.sqrt(s)
            else:
                m[i, jj] = s / m[jj, jj]
    for i in range(n):
        s = rhs[i]
        for kk in range(i):
            s -= m[i, kk] * out[kk]
        out[i] = s / m[i, i]
    for i in range(n - 1, -1, -1):
        s = out[i]
        for kk in range(i + 1, n):
            s -= m[kk, i] * out[kk]
        out[i] = s / m[i, i]
    # Reactive (added-mass) force on each link, -m_a (r''.n) n, for the thrust record.
    for j in range(n):
        an = 0.0
        for i in range(j + 1):
            cij = cphi[i] * cphi[j] + sphi[i] * sphi[j]
            sij = sphi[i] * cphi[j] - cphi[i] * sphi[j]
            an += a[j, i] * (out[i] * cij - dphi[i] * dphi[i] * sij)
        # F_y = -m_a an * n_y = m_a an sin(phi_j); thrust = -F_y
        thrust -= madd[j] * an * sphi[j]
    return thrust


@njit(cache=True)
def integrate(
    phi0,
    dphi0,
    beta,
    dbeta,
    nsub,
    dt,
    a,
    bmat,
    diag_inertia,
    madd,
    k,
    c,
    gsig,
    cd,
    cf,
    lengths,
    flow,
):
    """RK4 over ``len(beta)`` substeps of ``dt``; the base is linear within a substep.

    ``beta[s]`` is the servo angle at the start of substep s and ``dbeta[s]`` its (constant)
    rate over it. Returns the state and thrust at every ``nsub``-th substep boundary, starting
    with the initial state: arrays of ``len(beta) // nsub + 1`` rows.
    """
    n = phi0.shape[0]
    steps = beta.shape[0]
    n_out = steps // nsub + 1
    phi_out = np.empty((n_out, n))
    dphi_out = np.empty((n_out, n))
    thrust_out = np.empty(n_out)
    work = np.zeros((n + 10, n))
    phi = phi0.copy()
    dphi = dphi0.copy()
    k1 = np.empty(n)
    k2 = np.empty(n)
    k3 = np.empty(n)
    k4 = np.empty(n)
    p2 = np.empty(n)
    v2 = np.empty(n)
    acc = np.empty(n)
    args = (a, bmat, diag_inertia, madd, k, c, gsig, cd, cf, lengths, flow)
    b_last = beta[0]
    db_last = dbeta[0]
    for s in range(steps):
        b0 = beta[s]
        db = dbeta[s]
        bh = b0 + 0.5 * dt * db
        b1 = b0 + dt * db
        # The first stage is the state at the substep's start: at a sample boundary its
        # thrust is the sample's (taken with the servo rate of the interval that follows).
        thrust = _rhs(phi, dphi, b0, db, *args, k1, work)
        if s % nsub == 0:
            row = s // nsub
            thrust_out[row] = thrust
            phi_out[row] = phi
            dphi_out[row] = dphi
        for i in range(n):
            p2[i] = phi[i] + 0.5 * dt * dphi[i]
            v2[i] = dphi[i] + 0.5 * dt * k1[i]
        _rhs(p2, v2, bh, db, *args, k2, work)
        for i in range(n):
            p2[i] = phi[i] + 0.5 * dt * (dphi[i] + 0.5 * dt * k1[i])
            v2[i] = dphi[i] + 0.5 * dt * k2[i]
        _rhs(p2, v2, bh, db, *args, k3, work)
        for i in range(n):
            p2[i] = phi[i] + dt * (dphi[i] + 0.5 * dt * k2[i])
            v2[i] = dphi[i] + dt * k3[i]
        _rhs(p2, v2, b1, db, *args, k4, work)
        for i in range(n):
            phi[i] += dt * (dphi[i] + dt * (k1[i] + k2[i] + k3[i]) / 6.0)
            dphi[i] += dt * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]) / 6.0
        b_last = b1
        db_last = db
    thrust_out[n_out - 1] = _rhs(phi, dphi, b_last, db_last, *args, acc, work)
    phi_out[n_out - 1] = phi
    dphi_out[n_out - 1] = dphi
    return phi_out, dphi_out, thrust_out


def kernel_args(chain: Chain, flow_m_s: float = 0.0) -> tuple[Any, ...]:
    """The constant arrays the kernel takes, in its argument order, and the stream (m/s)."""
    a = chain.lever
    bmat = a.T @ np.diag(chain.mass) @ a
    return (
        np.ascontiguousarray(a),
        np.ascontiguousarray(bmat),
        chain.inertia + chain.added_inertia,
        chain.added_mass.copy(),
        chain.stiffness.copy(),
        chain.damping.copy(),
        chain.gauss_sigma.copy(),
        chain.drag_coef.copy(),
        chain.friction_coef.copy(),
        chain.lengths.copy(),
        float(flow_m_s),
    )


def centerline(
    lengths: NDArray[np.float64], phi: NDArray[np.float64], beta: NDArray[np.float64] | None = None
) -> NDArray[np.float64]:
    """Joint points (t, n+1, 2) of the chain from the root, lab frame (or relative to ``beta``)."""
    ang = phi if beta is None else phi - np.asarray(beta)[:, None]
    dx = -np.sin(ang) * lengths
    dy = np.cos(ang) * lengths
    pts = np.zeros((*ang.shape[:-1], ang.shape[-1] + 1, 2))
    pts[..., 1:, 0] = np.cumsum(dx, axis=-1)
    pts[..., 1:, 1] = np.cumsum(dy, axis=-1)
    return pts
