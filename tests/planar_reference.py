"""Independent reference of the planar stage's equations (thesis eq. 3.6), for the tests only.

Written differently from idmbench.model.planar_plant on purpose, sharing no code with it:

* world coordinates q = (x, y, theta, d_1, d_2, d_3), the full 6x6 mass matrix of eq. 3.6
  with theta inside sin/cos, assembled and solved at every stage (no elimination of the
  counter-masses, no body frame);
* the friction force computed from the current velocity at every stage (F = -Fs v / |v|: the
  sliding direction turns continuously, nothing held);
* a stuck coordinate is a constraint (its acceleration 0): the reduced system is solved for
  the free coordinates and the friction needed to hold it is read off its row of eq. 3.6;
* classical fixed-step RK4 (default 2.5 us); an event inside a step (stuck force beyond the
  friction limit, a sliding velocity reaching zero) is located by bisection on the step length,
  re-integrating from the step start, to 1e-13 s, and the step is continued after the switch.

Slow (pure Python), for a few cycles.
"""

from __future__ import annotations

import math

import numpy as np

FS = 20_000


class PlanarReference:
    """Fixed-step RK4 of eq. 3.6 with located stick/slip events; same physical parameters as
    PlanarParams (passed as that object, read attribute by attribute)."""

    def __init__(self, p, h_s: float = 2.5e-6, fs: int = FS, ext_force=(0.0, 0.0),
                 ext_moment=0.0):
        self.M, self.I, self.R = p.M, p.I, p.R
        self.m = np.array(p.m, float)
        self.k = np.array(p.k, float)
        self.c = np.array(p.c, float)
        self.r = np.array(p.r, float)
        self.phi = np.radians(np.array(p.phi_deg, float))
        self.dv = np.array(p.d, float)
        self.tau = 1.0 / (2 * math.pi * p.amp_cutoff_hz)
        n = (p.M + self.m.sum()) * p.g
        self.fs_n = p.mu * n
        self.reff = p.moment_factor * p.R
        self.ms_n = self.reff * self.fs_n
        self.limit = p.friction == "limit_surface"
        self.fext = np.array(ext_force, float)
        self.mext = float(ext_moment)
        self.nsub = int(round(1.0 / fs / h_s))
        self.dt = 1.0 / fs
        # state: q (6), qd (6), Va (3)
        self.s = np.zeros(15)
        self.tstuck = True
        self.rmode = 0  # 0 stuck, +1 / -1 sliding (limit law: tstuck covers both)
        self.ub = np.zeros(3)  # friction direction at a start from rest (generalised)

    # ------------------------------------------------------------------ dynamics
    def _mass(self, th):
        M, m, r = self.M, self.m, self.r
        s = np.sin(th + self.phi)
        c = np.cos(th + self.phi)
        A = np.zeros((6, 6))
        A[0, 0] = A[1, 1] = M + m.sum()
        A[0, 2] = A[2, 0] = -(m * r * s).sum()
        A[1, 2] = A[2, 1] = (m * r * c).sum()
        A[2, 2] = self.I + (m * r * r).sum()
        for i in range(3):
            A[0, 3 + i] = A[3 + i, 0] = m[i] * s[i]
            A[1, 3 + i] = A[3 + i, 1] = -m[i] * c[i]
            A[2, 3 + i] = A[3 + i, 2] = -m[i] * r[i]
            A[3 + i, 3 + i] = m[i]
        return A

    def _piezo(self, st, vc):
        d, dd, va = st[3:6], st[9:12], st[12:15]
        u = self.dv * va
        ud = self.dv * (vc - va) / self.tau
        return self.k * (d - u) + self.c * (dd - ud)

    def _friction(self, st, tstuck, rmode, first):
        """Known friction (Fx, Fy, Mo) of the sliding coordinates."""
        v = st[6:8]
        w = st[8]
        fx = fy = mo = 0.0
        if self.limit:
            if not tstuck:
                nu = np.array([v[0], v[1], self.reff * w])
                nn = math.sqrt(nu @ nu)
                uu = nu / nn if nn > 0 else self.ub
                fx, fy = -self.fs_n * uu[0], -self.fs_n * uu[1]
                mo = -self.fs_n * self.reff * uu[2]
            return fx, fy, mo
        if not tstuck:
            sp = math.hypot(v[0], v[1])
            if sp > 0:
                fx, fy = -self.fs_n * v[0] / sp, -self.fs_n * v[1] / sp
            else:
                fx, fy = -self.fs_n * self.ub[0], -self.fs_n * self.ub[1]
        if rmode != 0:
            mo = -rmode * self.ms_n
        return fx, fy, mo

    def _accel(self, st, vc, tstuck, rmode, first=False):
        """(qdd, held friction/moment needed (Fx, Fy, Mo) for the stuck coordinates)."""
        A = self._mass(st[2])
        p = self._piezo(st, vc)
        fx, fy, mo = self._friction(st, tstuck, rmode, first)
        b = np.array([self.fext[0] + fx, self.fext[1] + fy, self.mext + mo, -p[0], -p[1], -p[2]])
        held = []
        if tstuck:
            held += [0, 1]
        if (self.limit and tstuck) or (not self.limit and rmode == 0):
            held.append(2)
        free = [j for j in range(6) if j not in held]
        qdd = np.zeros(6)
        qdd[free] = np.linalg.solve(A[np.ix_(free, free)], b[free])
        need = A @ qdd - b  # friction that the held rows need (0 for free rows)
        return qdd, need

    def _deriv(self, st, vc, tstuck, rmode, first=False):
        qdd, _ = self._accel(st, vc, tstuck, rmode, first)
        out = np.empty(15)
        out[0:6] = st[6:12]
        out[6:12] = qdd
        out[12:15] = (vc - st[12:15]) / self.tau
        return out

    def _rk4(self, st, vc, h, tstuck, rmode):
        k1 = self._deriv(st, vc, tstuck, rmode, first=True)
        k2 = self._deriv(st + 0.5 * h * k1, vc, tstuck, rmode)
        k3 = self._deriv(st + 0.5 * h * k2, vc, tstuck, rmode)
        k4 = self._deriv(st + h * k3, vc, tstuck, rmode)
        new = st + h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
        if tstuck:
            new[0:2], new[6:8] = st[0:2], 0.0
        if (self.limit and tstuck) or (not self.limit and rmode == 0):
            new[2], new[8] = st[2], 0.0
        return new

    # ------------------------------------------------------------------ events
    def _events(self, st, vc, tstuck, rmode, vref, wref):
        """List of events true at st: 'tb', 'rb' (breakaway), 'ts', 'rs' (stop)."""
        ev = []
        _, need = self._accel(st, vc, tstuck, rmode)
        if self.limit:
            if tstuck:
                if (need[0] ** 2 + need[1] ** 2) / self.fs_n ** 2 + need[2] ** 2 / self.ms_n ** 2 > 1:
                    ev.append("tb")
            else:
                nu = np.array([st[6], st[7], self.reff * st[8]])
                if nu @ vref < 0:
                    ev.append("ts")
            return ev
        if tstuck:
            if need[0] ** 2 + need[1] ** 2 > self.fs_n ** 2:
                ev.append("tb")
        elif st[6] * vref[0] + st[7] * vref[1] < 0:
            ev.append("ts")
        if rmode == 0:
            if abs(need[2]) > self.ms_n:
                ev.append("rb")
        elif rmode * st[8] < 0:
            ev.append("rs")
        return ev

    def _break_dir(self, st, vc, dim):
        """Direction of a slide from rest: its acceleration is along its friction direction
        (fixed-point iteration on the acceleration direction)."""
        _, need = self._accel(st, vc, True, 0)
        w = -need[:dim] if dim == 2 else np.array([-need[0], -need[1], -need[2] / self.reff])
        u = w / math.sqrt(w @ w)
        for _ in range(200):
            self.ub = np.zeros(3)
            self.ub[:dim] = u
            qdd, _ = self._accel(st, vc, False, 0 if dim == 2 else 1, first=True)
            a = qdd[:2] if dim == 2 else np.array([qdd[0], qdd[1], self.reff * qdd[2]])
            un = a / math.sqrt(a @ a)
            if np.max(np.abs(un - u)) < 1e-14:
                u = un
                break
            u = 0.5 * (u + un)
            u /= math.sqrt(u @ u)
        self.ub = np.zeros(3)
        self.ub[:dim] = u

    def _switch(self, st, vc, ev):
        st = st.copy()
        _, need = self._accel(st, vc, self.tstuck, self.rmode)
        if "tb" in ev:
            self.tstuck = False
            self._break_dir(st, vc, 3 if self.limit else 2)
        if "rb" in ev:
            self.rmode = 1 if -need[2] > 0 else -1
        if "ts" in ev:
            # stop if the rest of the velocity is negligible, otherwise it only turned
            nu = np.array([st[6], st[7], self.reff * st[8] if self.limit else 0.0])
            if math.sqrt(nu @ nu) < 1e-9:
                st[6:8] = 0.0
                if self.limit:
                    st[8] = 0.0
                self.tstuck = True
                if self.limit:
                    self.rmode = 0
                _, need = self._accel(st, vc, True, 0)
                if self.limit:
                    brk = (need[0] ** 2 + need[1] ** 2) / self.fs_n ** 2 + need[2] ** 2 / self.ms_n ** 2 > 1
                else:
                    brk = need[0] ** 2 + need[1] ** 2 > self.fs_n ** 2
                if brk:
                    self.tstuck = False
                    self._break_dir(st, vc, 3 if self.limit else 2)
        if "rs" in ev:
            st[8] = 0.0
            self.rmode = 0
            _, need = self._accel(st, vc, self.tstuck, 0)
            if abs(need[2]) > self.ms_n:
                self.rmode = 1 if -need[2] > 0 else -1
        return st

    def _vref(self, st):
        if self.limit:
            nu = np.array([st[6], st[7], self.reff * st[8]])
        else:
            nu = np.array([st[6], st[7]])
        n = math.sqrt(nu @ nu)
        if n > 0:
            return nu / n
        return self.ub[:len(nu)].copy()

    def _step(self, st, vc, h):
        """Advance by h with event location."""
        left = h
        for _ in range(200):
            vref = self._vref(st)
            new = self._rk4(st, vc, left, self.tstuck, self.rmode)
            ev = self._events(new, vc, self.tstuck, self.rmode, vref, None)
            if not ev:
                return new
            lo, hi = 0.0, left
            while hi - lo > 1e-13:
                mid = 0.5 * (lo + hi)
                if self._events(self._rk4(st, vc, mid, self.tstuck, self.rmode), vc, self.tstuck,
                                self.rmode, vref, None):
                    hi = mid
                else:
                    lo = mid
            st = self._rk4(st, vc, hi, self.tstuck, self.rmode)
            ev = self._events(st, vc, self.tstuck, self.rmode, vref, None)
            st = self._switch(st, vc, ev)
            left -= hi
            if left <= 1e-13:
                return st
        return st

    def run(self, drive_v):
        """Pose (x, y, theta) at the start of each tick; drive (n, 3) volts held per tick."""
        drive = np.asarray(drive_v, float)
        out = np.empty((len(drive), 3))
        h = self.dt / self.nsub
        for i, vc in enumerate(drive):
            out[i] = self.s[0:3]
            st = self.s
            # a stuck coordinate may be beyond its limit at once when the drive steps
            ev = [e for e in self._events(st, vc, self.tstuck, self.rmode, self._vref(st), None)
                  if e in ("tb", "rb")]
            if ev:
                st = self._switch(st, vc, ev)
            for _ in range(self.nsub):
                st = self._step(st, vc, h)
            self.s = st
        return out
