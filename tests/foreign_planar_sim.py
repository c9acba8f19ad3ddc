"""A "foreign" simulator of the planar (2-D, three-actuator) stage, written independently of
``idmbench.model``: recordings of another tool, with its own numerics and its own forms of the
physics the nominal model leaves out, to prove ``idmbench diagnose`` on planar data it was not
built from. It uses nothing of idmbench but :mod:`idmbench.recording` (to return recordings in
the documented format) and the 1-D foreign simulator's waveform generator.

Plant (SI units; thesis eq. 3.6, Coriolis terms dropped)
--------------------------------------------------------
World coordinates q = (x, y, theta, d_1, d_2, d_3) with the full 6x6 mass matrix (theta inside
sin/cos; the matrix is inverted once per 50 us tick at the tick's angle). Piezo i: spring k_i and
damper c_i between plate and counter-mass, rest extension d_i Va_i, Va_i the first-order
amplifier output (integrated exactly per sub-step).

Numerics: Moreau-Jean velocity time-stepping with friction as a set-valued law at a fixed
sub-step (default 62.5 ns): per sub-step the free velocity, then the friction impulse on the
plate rows from the Delassus matrix W (plate block of the inverse mass matrix): stuck if the
impulse that stops the plate lies inside the friction set, otherwise the impulse on the boundary
of the set opposite to the end velocity (a fixed point); no event location, first order in the
step (the benchmark halves it). Nothing of this is shared with idmbench's plant (body axes,
exact matrix exponentials, located events) nor with tests/planar_reference.py (RK4, bisection).

Effects (``ForeignPlanar`` fields; the forms are this simulator's own)
----------------------------------------------------------------------
* actuator mismatch: per-actuator ``d``, ``k`` (and ``c``, ``m``) are separate fields;
* ``law = "limit"``: coupled friction with a *superellipsoid* limit surface
  (|F| / Fs)^p + (|M| / Ms)^p <= 1 (``ls_exponent`` p; 2 is the ellipsoid), maximum dissipation;
* ``pressure_exponent`` n: contact pressure ~ r^n on the disc of radius R, so the friction moment is
  (n + 2) / (n + 3) R mu N (n = 0: uniform, 2/3);
* ``tilt_deg`` / ``tilt_azimuth_deg``: the guide tilted, uphill toward the azimuth: gravity acts on
  the plate *and on each counter-mass* along the slope (their tangential components load the
  piezos), the normal force is (M + sum m) g cos(tilt);
* a cable of its own form: a string from a world ``cable_anchor`` (m) to a point of the plate at
  body offset ``cable_attach`` (m), tension ``cable_t0_n + cable_k (|anchor - P| - |anchor - P0|)``
  (never negative): a force toward the anchor and its moment about the centre;
* direction-dependent friction: mu (1 + ``aniso`` cos(psi - ``aniso_dir_deg``)), psi the sliding
  direction (the thesis' first explanation of its forward/backward difference, Ch. 4.2).

Sensor: three HP10885A axes (x beam at y = 0, two y beams a baseline apart, plane mirrors
``mirror_m`` from the centre), Gaussian noise ``noise_m`` per axis, rounding to counts of
lambda / 128 x compensation, decoded exactly back to x, y, theta.
"""

from __future__ import annotations

import math
import zlib
from dataclasses import dataclass, field

import numba
import numpy as np
from foreign_sim import drive_codes

from idmbench.recording import PlanarRecording

FS_HZ = 20_000
LAMBDA_M = 632.99135e-9
COMPENSATION = 0.9997288
COUNT_M = LAMBDA_M / 128 * COMPENSATION


@dataclass
class ForeignPlanar:
    """The foreign planar stage (SI units, angles in degrees)."""

    M: float = 0.25
    I: float = 0.0008
    R: float = 0.062
    mu: float = 0.3
    g: float = 9.81
    amp_hz: float = 10_000.0
    m: tuple = (0.05, 0.05, 0.05)
    k: tuple = (1e7, 1e7, 1e7)
    c: tuple = (200.0, 200.0, 200.0)
    r: tuple = (0.05, 0.05, 0.05)
    phi_deg: tuple = (90.0, 210.0, 330.0)
    d: tuple = (1e-7, 1e-7, 1e-7)
    law: str = "decoupled"
    ls_exponent: float = 2.0
    pressure_exponent: float = 0.0
    tilt_deg: float = 0.0
    tilt_azimuth_deg: float = 0.0
    cable_anchor: tuple = (0.0, 0.0)
    cable_attach: tuple = (0.0, 0.0)
    cable_t0_n: float = 0.0
    cable_k: float = 0.0
    aniso: float = 0.0
    aniso_dir_deg: float = 0.0
    noise_m: float = 2e-9
    seed: int = 1
    baseline_m: float = 0.08
    mirror_m: float = 0.062
    h_s: float = 0.0625e-6
    meta: dict = field(default_factory=dict)

    def vector(self) -> np.ndarray:
        """Scalar parameters packed for the kernel (see _run's unpacking)."""
        n = (self.pressure_exponent + 2.0) / (self.pressure_exponent + 3.0)
        cab = self.cable_k != 0.0 or self.cable_t0_n != 0.0
        return np.array([self.M, self.I, self.R, self.mu, self.g, 1.0 / (2 * math.pi * self.amp_hz),
                         1.0 if self.law == "limit" else 0.0, self.ls_exponent, n,
                         math.radians(self.tilt_deg), math.radians(self.tilt_azimuth_deg),
                         self.cable_anchor[0], self.cable_anchor[1], self.cable_attach[0], self.cable_attach[1],
                         self.cable_t0_n, self.cable_k, 1.0 if cab else 0.0, self.aniso,
                         math.radians(self.aniso_dir_deg)], dtype=np.float64)


@numba.njit(cache=True)
def _friction_point(vt0, vt1, wr, fs, ms, p):
    """Friction (Fx, Fy, M) on the superellipsoid limit surface whose normal is along (vt, wr)."""
    a_t = math.hypot(vt0, vt1)
    a_w = abs(wr)
    if a_t == 0.0 and a_w == 0.0:
        return 0.0, 0.0, 0.0
    if a_w == 0.0:
        a, b = 1.0, 0.0
    elif a_t == 0.0:
        a, b = 0.0, 1.0
    else:
        s = (a_t / a_w) ** (1.0 / (p - 1.0))
        b = (1.0 + s ** p) ** (-1.0 / p)
        a = s * b
    fx = -fs * a * vt0 / a_t if a_t > 0.0 else 0.0
    fy = -fs * a * vt1 / a_t if a_t > 0.0 else 0.0
    mo = -ms * b * (1.0 if wr > 0.0 else -1.0) if a_w > 0.0 else 0.0
    return fx, fy, mo


@numba.njit(cache=True)
def _run(drive, P, m, k, c, r, phi, dv, h, nsub, out):
    M, I, R, mu, g, tau = P[0], P[1], P[2], P[3], P[4], P[5]
    limit, pexp, mfac = P[6] > 0.5, P[7], P[8]
    tilt, taz = P[9], P[10]
    ax, ay, ox, oy, t0, kc, cab = P[11], P[12], P[13], P[14], P[15], P[16], P[17] > 0.5
    aniso, adir = P[18], P[19]
    mt = M + m.sum()
    n_force = mt * g * math.cos(tilt)
    fs0 = mu * n_force
    reff = mfac * R
    gsx = -g * math.sin(tilt) * math.cos(taz)  # gravity along the slope, per unit mass
    gsy = -g * math.sin(tilt) * math.sin(taz)
    l0 = math.hypot(ax - ox, ay - oy)
    q = np.zeros(6)
    u = np.zeros(6)
    va = np.zeros(3)
    A = np.zeros((6, 6))
    b = np.zeros(6)
    uf = np.zeros(6)
    W = np.zeros((3, 3))
    decay = math.exp(-h / tau)
    for i in range(drive.shape[0]):
        out[i, 0], out[i, 1], out[i, 2] = q[0], q[1], q[2]
        th = q[2]
        s = np.sin(th + phi)
        co = np.cos(th + phi)
        A[:, :] = 0.0
        A[0, 0] = mt
        A[1, 1] = mt
        A[0, 2] = -(m * r * s).sum()
        A[2, 0] = A[0, 2]
        A[1, 2] = (m * r * co).sum()
        A[2, 1] = A[1, 2]
        A[2, 2] = I + (m * r * r).sum()
        for j in range(3):
            A[0, 3 + j] = m[j] * s[j]
            A[3 + j, 0] = A[0, 3 + j]
            A[1, 3 + j] = -m[j] * co[j]
            A[3 + j, 1] = A[1, 3 + j]
            A[2, 3 + j] = -m[j] * r[j]
            A[3 + j, 2] = A[2, 3 + j]
            A[3 + j, 3 + j] = m[j]
        Ai = np.linalg.inv(A)
        W[:, :] = Ai[0:3, 0:3]
        Wi = np.linalg.inv(W)
        cth, sth = math.cos(th), math.sin(th)
        for _ in range(nsub):
            # piezo forces (amplifier output and its rate at the sub-step start)
            b[:] = 0.0
            for j in range(3):
                vc = drive[i, j]
                vad = (vc - va[j]) / tau
                pj = k[j] * (q[3 + j] - dv[j] * va[j]) + c[j] * (u[3 + j] - dv[j] * vad)
                b[3 + j] = -pj
                # gravity along the slope on the counter-mass: its tangential component
                b[3 + j] += m[j] * (gsx * s[j] - gsy * co[j])
                b[2] += m[j] * (gsx * (-r[j] * s[j] + q[3 + j] * co[j]) + gsy * (r[j] * co[j] + q[3 + j] * s[j]))
                va[j] = vc + (va[j] - vc) * decay
            b[0] += mt * gsx
            b[1] += mt * gsy
            if cab:
                px = q[0] + cth * ox - sth * oy
                py = q[1] + sth * ox + cth * oy
                lx, ly = ax - px, ay - py
                ln = math.hypot(lx, ly)
                ten = max(0.0, t0 + kc * (ln - l0))
                fx, fy = ten * lx / ln, ten * ly / ln
                b[0] += fx
                b[1] += fy
                b[2] += (px - q[0]) * fy - (py - q[1]) * fx
            for a_ in range(6):
                acc = 0.0
                for c_ in range(6):
                    acc += Ai[a_, c_] * b[c_]
                uf[a_] = u[a_] + h * acc
            # friction impulse on the plate rows
            lam0 = lam1 = lam2 = 0.0
            vx, vy, w = uf[0], uf[1], uf[2]
            # direction of (impending) sliding for the direction-dependent friction
            sp = math.hypot(vx, vy)
            fs = fs0
            if aniso != 0.0 and sp > 0.0:
                fs = fs0 * (1.0 + aniso * (vx * math.cos(adir) + vy * math.sin(adir)) / sp)
            ms = reff * fs
            stuck_t = False
            stuck_r = False
            if limit:
                s0 = -(Wi[0, 0] * vx + Wi[0, 1] * vy + Wi[0, 2] * w)
                s1 = -(Wi[1, 0] * vx + Wi[1, 1] * vy + Wi[1, 2] * w)
                s2 = -(Wi[2, 0] * vx + Wi[2, 1] * vy + Wi[2, 2] * w)
                if (math.hypot(s0, s1) / (h * fs)) ** pexp + (abs(s2) / (h * ms)) ** pexp <= 1.0:
                    lam0, lam1, lam2 = s0, s1, s2
                    stuck_t = stuck_r = True
                else:
                    ex, ey, ew = vx, vy, w
                    for _it in range(30):
                        fx, fy, mo = _friction_point(ex, ey, reff * ew, fs, ms, pexp)
                        l0n, l1n, l2n = h * fx, h * fy, h * mo
                        nx = vx + W[0, 0] * l0n + W[0, 1] * l1n + W[0, 2] * l2n
                        ny = vy + W[1, 0] * l0n + W[1, 1] * l1n + W[1, 2] * l2n
                        nw = w + W[2, 0] * l0n + W[2, 1] * l1n + W[2, 2] * l2n
                        ex, ey, ew = 0.5 * (ex + nx), 0.5 * (ey + ny), 0.5 * (ew + nw)
                        lam0, lam1, lam2 = l0n, l1n, l2n
            else:
                for _sweep in range(2):
                    tx = vx + W[0, 2] * lam2
                    ty = vy + W[1, 2] * lam2
                    det = W[0, 0] * W[1, 1] - W[0, 1] * W[1, 0]
                    s0 = -(W[1, 1] * tx - W[0, 1] * ty) / det
                    s1 = -(-W[1, 0] * tx + W[0, 0] * ty) / det
                    if math.hypot(s0, s1) <= h * fs:
                        lam0, lam1 = s0, s1
                        stuck_t = True
                    else:
                        ex, ey = tx, ty
                        for _it in range(4):
                            en = math.hypot(ex, ey)
                            lam0, lam1 = -h * fs * ex / en, -h * fs * ey / en
                            ex = tx + W[0, 0] * lam0 + W[0, 1] * lam1
                            ey = ty + W[1, 0] * lam0 + W[1, 1] * lam1
                        stuck_t = False
                    wf = w + W[2, 0] * lam0 + W[2, 1] * lam1
                    sr = -wf / W[2, 2]
                    if abs(sr) <= h * ms:
                        lam2 = sr
                        stuck_r = True
                    else:
                        lam2 = -h * ms if wf > 0.0 else h * ms
                        stuck_r = False
            for a_ in range(6):
                u[a_] = uf[a_] + Ai[a_, 0] * lam0 + Ai[a_, 1] * lam1 + Ai[a_, 2] * lam2
            if stuck_t:
                u[0] = 0.0
                u[1] = 0.0
            if stuck_r:
                u[2] = 0.0
            for a_ in range(6):
                q[a_] += h * u[a_]


def simulate(stage: ForeignPlanar, drive_v: np.ndarray) -> np.ndarray:
    """True poses (n, 3) x_m, y_m, theta_rad at the start of each tick; drive (n, 3) volts held per tick."""
    drive = np.ascontiguousarray(drive_v, dtype=np.float64)
    nsub = int(round(1.0 / FS_HZ / stage.h_s))
    out = np.empty((len(drive), 3))
    arr = lambda t: np.array(t, dtype=np.float64)
    _run(drive, stage.vector(), arr(stage.m), arr(stage.k), arr(stage.c), arr(stage.r),
         np.radians(arr(stage.phi_deg)), arr(stage.d), 1.0 / FS_HZ / nsub, nsub, out)
    return out


def measure(stage: ForeignPlanar, pose: np.ndarray, key: bytes) -> np.ndarray:
    """Poses as the three-beam laser reports them: noise and counts on each beam, decoded exactly."""
    x, y, th = pose[:, 0], pose[:, 1], pose[:, 2]
    a, b = stage.mirror_m, stage.baseline_m
    t = np.tan(th)
    s = 1.0 / np.cos(th) - 1.0
    beams = np.stack([x + y * t + a * s, y + (b / 2 - x) * t + a * s, y + (-b / 2 - x) * t + a * s], axis=1)
    rng = np.random.default_rng([stage.seed, zlib.crc32(key)])
    beams = np.round((beams + rng.normal(0.0, stage.noise_m, beams.shape)) / COUNT_M) * COUNT_M
    tt = (beams[:, 1] - beams[:, 2]) / b
    th_m = np.arctan(tt)
    sm = 1.0 / np.cos(th_m) - 1.0
    A_ = beams[:, 0] - a * sm
    B_ = 0.5 * (beams[:, 1] + beams[:, 2]) - a * sm
    den = 1.0 + tt * tt
    return np.stack([(A_ - B_ * tt) / den, (B_ + A_ * tt) / den, th_m], axis=1)


def channel_codes(wave: str, amp_v: float, freq_hz: float, duty: float, cycles: int, hold_s: float) -> np.ndarray:
    """One channel's DA codes; a backward sawtooth (duty < 0.5) is the code mirror of the forward
    one of duty 1 - duty, so the fast edges of a pair coincide (as the bench aligns them)."""
    if wave == "off":
        return drive_codes("hold", 0.0, freq_hz, 0.5, cycles, hold_s)
    if wave == "sawtooth" and duty < 0.5:
        fwd = drive_codes("sawtooth", amp_v, freq_hz, 1.0 - duty, cycles, 0.0).astype(np.int64)
        top = int(round(amp_v / 100.0 * 255))
        tail = np.zeros(int(round(hold_s * FS_HZ)), dtype=np.int64)
        return np.concatenate([top - fwd, tail]).astype(np.uint8)
    return drive_codes(wave, amp_v, freq_hz, duty, cycles, hold_s)


def record(stage: ForeignPlanar, name: str, channels: list[tuple], cycles: int, hold_s: float = 0.005) -> PlanarRecording:
    """One planar run: ``channels`` = three (wave, amp_v, freq_hz, duty) or ("off",)."""
    cols = []
    for ch in channels:
        if ch[0] == "off":
            cols.append(None)
        else:
            cols.append(channel_codes(ch[0], ch[1], ch[2], ch[3], cycles, hold_s))
    n = max(len(cc) for cc in cols if cc is not None)
    codes = np.column_stack([np.zeros(n, np.uint8) if cc is None else cc for cc in cols])
    volts = codes.astype(np.float64) * 100.0 / 255.0
    pose = measure(stage, simulate(stage, volts), name.encode() + codes.tobytes())
    meta = {"stage": "planar", "fs_hz": FS_HZ, "optics_n": 128, "source": "foreign_planar_sim", "cycles": cycles,
            "hold_s": hold_s, "laser_baseline_m": stage.baseline_m, "laser_mirror_offset_m": stage.mirror_m}
    return PlanarRecording(meta={k: str(v) for k, v in meta.items()}, t_s=np.arange(n) / FS_HZ, drive_v=volts,
                           pose=pose, name=name)


def plan_recordings(stage: ForeignPlanar, plan) -> list[PlanarRecording]:
    """The runs of a plan (objects with ``name`` and ``spec.channels`` / ``cycles`` / ``hold_s``, as
    idmbench's planar plan) made on this stage: the user's commands, this simulator's physics."""
    recs = []
    for ex in plan:
        s = ex.spec
        if any(c.phase for c in s.channels):
            raise ValueError("phase offsets are not generated here")
        chans = [("off",) if c.wave == "off" else (c.wave, c.amp_v, c.freq_hz, c.duty) for c in s.channels]
        recs.append(record(stage, ex.name, chans, int(s.cycles), float(s.hold_s)))
    return recs
