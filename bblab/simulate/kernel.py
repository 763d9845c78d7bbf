# kernel.py - the compiled per-scenario loop (numba): plant, sensors, controller, actuator chain
"""The sampled-data loop as one compiled loop per scenario, for one run or a batch.

:func:`bblab.simulate.engine.run_loop` calls :func:`run` when numba is available (and
:func:`enabled`): every scenario runs its own loop over samples in machine code, the
scenarios split between threads (numba releases the GIL). It is the same algorithm as the
numpy engine (:class:`bblab.simulate.plant._Dynamics` and the loop in ``run_loop``), written
for one scenario in plain floats: the motor solved exactly under the held voltage, the spool
integrated with fixed RK4 substeps, the exact ZOH for the linear plant, then the sensors,
the control law and the actuator chain at each sample. ``tests/test_kernel.py`` holds the two
paths to each other, to the engine of the commit before this one and to scipy's
``solve_ivp`` of the same sampled loop.

Why numba: the loop is sequential in time, so numpy can only vectorise over scenarios; one run
(n = 1) then pays numpy's call overhead ~40 times per 1 ms substep. Compiled, one 5 s run takes
well under a millisecond of compute and a batch runs near the machine's limit
(``benchmarks/bench_core.py``). Without numba (a platform it does not support yet) or with
``BBLAB_NUMBA=0``, the numpy engine runs instead, with the same results to round-off. The
load torque (``load=True``) off the exact linear plant is not in the kernel: such runs take
the numpy engine too.

The functions are plain Python until :func:`compiled` jits them, with ``cache=True``: the
first call on a machine compiles (about 5 s of CPU), and numba keeps the machine code in
``__pycache__`` (or its user cache), so every later interpreter loads it in a fraction of a
second. :func:`warm` compiles ahead, for a setup script.
"""

from __future__ import annotations

import math
import os
import threading

import numpy as np

__all__ = ["ENV", "compiled", "enabled", "motor_table", "plant_step", "run", "threads", "warm"]

#: Environment variable: ``0`` turns the compiled kernel off (the numpy engine runs).
ENV = "BBLAB_NUMBA"

# --- settings, packed into two small arrays so that one compiled signature serves all runs --
# integer settings
I_MODE, I_NONLIN, I_FRIC, I_BACKLASH, I_BEAM_ENDS, I_SUB = 0, 1, 2, 3, 4, 5
I_VEL, I_DELAY, I_SAT, I_PWM, I_DZ, I_PING, I_TILT, I_NX, I_NTH = 6, 7, 8, 9, 10, 11, 12, 13, 14
I_RECORD, I_KEEP_U, I_INTEG, I_TILT_FS, I_S_ECHO, I_S_TILT, I_S_MOTOR = 15, 16, 17, 18, 19, 20, 21
N_INT = 22
# float settings
F_T, F_VEPS, F_L, F_ALPHA, F_IG, F_SAT = 0, 1, 2, 3, 4, 5
F_D0, F_CS, F_RMIN, F_RMAX, F_TOFF, F_TSENS, F_TVREF, F_SX, F_STH = 6, 7, 8, 9, 10, 11, 12, 13, 14
N_FLOAT = 15
# per-scenario coefficients (co)
C_A, C_C, C_P, C_B, C_LAM, C_MUC, C_MUS, C_HALF, C_DZ, C_NBAR = 0, 1, 2, 3, 4, 5, 6, 7, 8, 9
C_K = 10  # K[0..3] at 10..13
N_CO = 14
# per-scenario plant state (st)
S_X, S_V, S_TH, S_OM, S_THB, S_FALLEN = 0, 1, 2, 3, 4, 5
N_ST = 6
# per-scenario controller state (cs)
Q_VX, Q_VT, Q_XP, Q_TP, Q_HELD, Q_UPREV, Q_INTEG, Q_XBAR = 0, 1, 2, 3, 4, 5, 6, 7  # xbar 7..10
Q_HAS_PREV, Q_HAS_HELD, Q_HAS_XBAR, Q_PEAK = 11, 12, 13, 14
N_CS = 15

MODE_EXACT, MODE_SPLIT = 0, 1

#: Scenarios advanced together: their RK4 substeps are independent, so the processor overlaps
#: them, about twice as fast as one scenario after the other, whose every substep waits on the
#: one before.
LANES = 4
VEL_TRUE, VEL_DIFF, VEL_OBS = 0, 1, 2

#: The PING's echo limits (µs) and the PWM conversion, as in sensors.Ping and blocks.
_ECHO_MIN, _ECHO_MAX = 115.0, 18500.0
_PWM_CPV, _PWM_MAX = 255.0 / 12.0, 255.0
_EDGE = 1.0 - 1e-12

# sin θ for the spool's drive, |θ| <= 0.5 rad, as its Taylor series to θ^15: the first term
# left out, θ^17/17!, is below 5e-20 relative, so the sum is sin θ to rounding (within an ulp
# of libm's, tested). It is needed 2m + 1 times a period; libm's sin cost ~10 % of a batch.
_SIN_RANGE = 0.5
_S3, _S5, _S7 = -1.0 / 6.0, 1.0 / 120.0, -1.0 / 5040.0
_S9, _S11 = 1.0 / 362880.0, -1.0 / 39916800.0
_S13, _S15 = 1.0 / 6227020800.0, -1.0 / 1307674368000.0


def _advance_lanes(nl, act, X, V, TH, OM, THB, FALLEN, U, A, C, B, HALF, MUC, MUS, tabs, h, m,
                   nonlinear, friction, backlash, v_eps, S, W):
    """One held-voltage period of the plants in lanes 0 .. nl-1 with ``act`` set: the motor
    solved exactly at the RK4 stage times (``tabs[l]``: :func:`motor_table`), the spool by RK4
    substeps (plant._Dynamics._split), the lanes' substeps interleaved. Updates X, V, TH (motor
    side), OM and THB (beam side) in place.
    """
    nj = 2 * m + 1
    for l in range(nl):
        if not act[l]:
            continue
        th, om, bu, a, c, half = TH[l], OM[l], B[l] * U[l], A[l], C[l], HALF[l]
        prev = THB[l]
        th_j = th
        om_j = om
        for j in range(nj):
            E, G1, G2 = tabs[l, 0, j], tabs[l, 1, j], tabs[l, 2, j]
            om_j = om * E + bu * G1
            th_j = th + om * G1 + bu * G2
            if backlash:
                lo, hi = th_j - half, th_j + half  # numpy.clip (min/max compile slowly)
                prev = hi if prev > hi else (lo if prev < lo else prev)
                d = th_j - prev
                wb = om_j if (abs(d) >= half * _EDGE and d * om_j > 0.0) else 0.0
                tb = prev
            else:
                wb = om_j
                tb = th_j
            if nonlinear:
                if -_SIN_RANGE <= tb <= _SIN_RANGE:
                    t2 = tb * tb
                    sn = tb + tb * t2 * (_S3 + t2 * (_S5 + t2 * (_S7 + t2 * (_S9 + t2 * (
                        _S11 + t2 * (_S13 + t2 * _S15))))))
                else:
                    sn = math.sin(tb)
                S[l, j] = a * sn
                W[l, j] = c * wb * wb
            else:
                S[l, j] = a * tb
                W[l, j] = 0.0
        TH[l], OM[l] = th_j, om_j
        THB[l] = prev if backlash else th_j
    h2, h6, hh2, hh6 = h / 2, h / 6, h * h / 2, h * h / 6
    h2h2 = h2 * h2
    for i in range(m):
        j0 = 2 * i
        for l in range(nl):
            if not act[l]:
                continue
            x, v = X[l], V[l]
            S0, S1, S2 = S[l, j0], S[l, j0 + 1], S[l, j0 + 2]
            W0, W1, W2 = W[l, j0], W[l, j0 + 1], W[l, j0 + 2]
            frozen = FALLEN[l] != 0.0
            sgn = 0.0
            if friction:
                a0 = S0 + W0 * x if nonlinear else S0
                moving = abs(v) > v_eps
                stick = (not moving) and abs(a0) <= MUS[l]
                w = v if moving else a0
                sgn = 1.0 if w > 0.0 else (-1.0 if w < 0.0 else w)  # numpy.sign
                fric = 0.0 if stick else -MUC[l] * sgn
                if stick:
                    frozen = True
                    v = 0.0
                S0, S1, S2 = S0 + fric, S1 + fric, S2 + fric
            if frozen:
                V[l] = 0.0
                continue
            hv = h * v
            if nonlinear:
                k1 = S0 + W0 * x
                y2 = x + 0.5 * hv
                k2 = S1 + W1 * y2
                k3 = S1 + W1 * (y2 + h2h2 * k1)
                k4 = S2 + W2 * (x + hv + hh2 * k2)
            else:
                k1, k2, k3, k4 = S0, S1, S1, S2
            vn = v + h6 * (k1 + 2.0 * (k2 + k3) + k4)
            if friction and vn * sgn < 0.0:
                vn = 0.0
            X[l] = x + hv + hh6 * (k1 + k2 + k3)
            V[l] = vn


def motor_table(p, dt, m, tab):
    """exp(−p·τ) and its integrals at the RK4 stage times τ_j = j·h/2 (plant._Dynamics)."""
    for j in range(2 * m + 1):
        tau = j * (dt / m / 2)
        E = math.exp(-p * tau)
        G1 = (1.0 - E) / p
        tab[0, j], tab[1, j], tab[2, j] = E, G1, (tau - G1) / p


def plant_step(st, co, tabs, zoh, wk, act, S, W, u, dt, m, exact, nonlinear, friction,
               backlash, v_eps):
    """One period of one plant (:class:`bblab.simulate.plant.Plant`), ``st`` updated in place.

    ``st`` is [x, v, th, om, thb, fallen]; ``co`` the row of coefficients of :func:`run`;
    ``tabs`` (1, 3, 2m + 1), ``wk`` (1,), ``act`` [True], ``S``, ``W`` (1, 2m + 1) work arrays.
    """
    if exact:
        x, v, th, om = st[0], st[1], st[2], st[3]
        x1 = zoh[0] * x + zoh[1] * v + zoh[2] * th + zoh[3] * om + zoh[16] * u
        v1 = zoh[4] * x + zoh[5] * v + zoh[6] * th + zoh[7] * om + zoh[17] * u
        th1 = zoh[8] * x + zoh[9] * v + zoh[10] * th + zoh[11] * om + zoh[18] * u
        om1 = zoh[12] * x + zoh[13] * v + zoh[14] * th + zoh[15] * om + zoh[19] * u
        if st[5] != 0.0:
            x1, v1 = x, 0.0
        st[0], st[1], st[2], st[3], st[4] = x1, v1, th1, om1, th1
        return
    wk[0] = u
    _advance_lanes(1, act, st[0:1], st[1:2], st[2:3], st[3:4], st[4:5], st[5:6], wk,
                   co[C_A : C_A + 1], co[C_C : C_C + 1], co[C_B : C_B + 1],
                   co[C_HALF : C_HALF + 1], co[C_MUC : C_MUC + 1], co[C_MUS : C_MUS + 1],
                   tabs, dt / m, m, nonlinear, friction, backlash, v_eps, S, W)


def _scenarios(i0, i1, k0, k1, N, ip, fp, co, zoh, st, cs, ref, noise, obs,
               out_x, out_u, out_states, out_meas, fell):
    """Samples k0 .. k1-1 of scenarios i0 .. i1-1 (the loop of engine.run_loop, per scenario),
    :data:`LANES` scenarios at a time."""
    T = fp[F_T]
    exact, m = ip[I_MODE] == MODE_EXACT, ip[I_SUB]
    nonlinear, friction, backlash = ip[I_NONLIN] != 0, ip[I_FRIC] != 0, ip[I_BACKLASH] != 0
    beam_ends, half_length, v_eps = ip[I_BEAM_ENDS] != 0, fp[F_L], fp[F_VEPS]
    vel, delay, integ_on = ip[I_VEL], ip[I_DELAY] != 0, ip[I_INTEG] != 0
    sat, pwm, use_dz = ip[I_SAT] != 0, ip[I_PWM] != 0, ip[I_DZ] != 0
    ping, tilt = ip[I_PING] != 0, ip[I_TILT] != 0
    record, keep_u = ip[I_RECORD] != 0, ip[I_KEEP_U] != 0
    nx, nth = ip[I_NX] != 0, ip[I_NTH] != 0
    alpha, ig, satv = fp[F_ALPHA], fp[F_IG], fp[F_SAT]
    sx, sth = fp[F_SX], fp[F_STH]
    d0, c_snd, rmin, rmax = fp[F_D0], fp[F_CS], fp[F_RMIN], fp[F_RMAX]
    toff, tsens, tvref, tfs = fp[F_TOFF], fp[F_TSENS], fp[F_TVREF], float(ip[I_TILT_FS])
    s_echo, s_tilt, s_motor = ip[I_S_ECHO], ip[I_S_TILT], ip[I_S_MOTOR]
    nsig = out_meas.shape[0]
    ch_th = 1 if nx else 0
    h = T / m
    nj = 2 * m + 1
    tabs = np.empty((LANES, 3, nj))
    S = np.empty((LANES, nj))
    W = np.empty((LANES, nj))
    act = np.zeros(LANES, dtype=np.bool_)
    X, V, TH, OM, THB = np.empty(LANES), np.empty(LANES), np.empty(LANES), np.empty(LANES), \
        np.empty(LANES)
    FALLEN, U = np.zeros(LANES), np.zeros(LANES)
    A, C, B = np.empty(LANES), np.empty(LANES), np.empty(LANES)
    HALF, MUC, MUS = np.empty(LANES), np.empty(LANES), np.empty(LANES)
    nref, nzoh = ref.shape[0], zoh.shape[0]
    for g0 in range(i0, i1, LANES):
        nl = min(LANES, i1 - g0)
        for l in range(nl):
            i = g0 + l
            act[l] = fell[i] < 0
            X[l], V[l], TH[l], OM[l], THB[l] = st[i, 0], st[i, 1], st[i, 2], st[i, 3], st[i, 4]
            A[l], C[l], B[l] = co[i, C_A], co[i, C_C], co[i, C_B]
            HALF[l], MUC[l], MUS[l] = co[i, C_HALF], co[i, C_MUC], co[i, C_MUS]
            if act[l] and not exact:
                motor_table(co[i, C_P], T, m, tabs[l])
        for k in range(k0, k1):
            live = False
            for l in range(nl):
                if not act[l]:
                    continue
                live = True
                i = g0 + l
                x, v, th, om, thb, half = X[l], V[l], TH[l], OM[l], THB[l], HALF[l]
                # the beam as the ball and the tilt sensor see it (the motor side with backlash)
                if backlash:
                    d = th - thb
                    engaged = (d >= half * _EDGE and om > 0.0) or (d <= -half * _EDGE and om < 0.0)
                    wb = om if engaged else 0.0
                    tb = thb
                else:
                    wb, tb = om, th
                if record:
                    out_states[i, k, 0] = x
                    out_states[i, k, 1] = v
                    out_states[i, k, 2] = tb
                    out_states[i, k, 3] = wb
                out_x[i, k] = x
                xt = x + sx * noise[k - k0, 0, i] if nx else x
                tht = tb + sth * noise[k - k0, ch_th, i] if nth else tb
                echo = 0.0
                xm = xt
                if ping:
                    dist = xt + d0
                    if dist >= rmin and dist <= rmax:  # else no echo (0)
                        echo = math.floor(2.0 * dist / c_snd * 1e6 + 0.5)
                    if echo >= _ECHO_MIN and echo <= _ECHO_MAX:
                        xm = c_snd * echo * 1e-6 / 2 - d0
                    elif cs[i, Q_HAS_HELD] != 0.0:
                        xm = cs[i, Q_HELD]
                    cs[i, Q_HELD], cs[i, Q_HAS_HELD] = xm, 1.0
                cnt = 0.0
                thm = tht
                if tilt:
                    cnt = math.floor((toff + tsens * math.sin(tht)) / tvref * tfs + 0.5)
                    cnt = tfs if cnt > tfs else (0.0 if cnt < 0.0 else cnt)
                    sn = (cnt / tfs * tvref - toff) / tsens
                    thm = math.asin(1.0 if sn > 1.0 else (-1.0 if sn < -1.0 else sn))
                if vel == VEL_TRUE:
                    fx, fv, ft, fw = xm, v, thm, wb
                elif vel == VEL_DIFF:
                    if cs[i, Q_HAS_PREV] != 0.0:
                        vx = alpha * cs[i, Q_VX] + (1 - alpha) * (xm - cs[i, Q_XP]) / T
                        vt = alpha * cs[i, Q_VT] + (1 - alpha) * (thm - cs[i, Q_TP]) / T
                    else:
                        vx, vt = 0.0, 0.0
                        cs[i, Q_HAS_PREV] = 1.0
                    cs[i, Q_VX], cs[i, Q_VT], cs[i, Q_XP], cs[i, Q_TP] = vx, vt, xm, thm
                    fx, fv, ft, fw = xm, vx, thm, vt
                else:
                    if cs[i, Q_HAS_XBAR] == 0.0:
                        cs[i, Q_XBAR], cs[i, Q_XBAR + 1] = xm, 0.0
                        cs[i, Q_XBAR + 2], cs[i, Q_XBAR + 3] = thm, 0.0
                        cs[i, Q_HAS_XBAR] = 1.0
                    xb0, xb1 = cs[i, Q_XBAR], cs[i, Q_XBAR + 1]
                    xb2, xb3 = cs[i, Q_XBAR + 2], cs[i, Q_XBAR + 3]
                    # obs: Phi (4x4) at 0, Gam at 16, L (4x2) at 20, C (2x4) at 28
                    e0 = xm - (xb0 * obs[28] + xb1 * obs[29] + xb2 * obs[30] + xb3 * obs[31])
                    e1 = thm - (xb0 * obs[32] + xb1 * obs[33] + xb2 * obs[34] + xb3 * obs[35])
                    fx = xb0 + (e0 * obs[20] + e1 * obs[21])
                    fv = xb1 + (e0 * obs[22] + e1 * obs[23])
                    ft = xb2 + (e0 * obs[24] + e1 * obs[25])
                    fw = xb3 + (e0 * obs[26] + e1 * obs[27])
                r = ref[i if nref > 1 else 0, k]
                ucmd = co[i, C_NBAR] * r - (co[i, C_K] * fx + co[i, C_K + 1] * fv
                                            + co[i, C_K + 2] * ft + co[i, C_K + 3] * fw)
                if integ_on:
                    ucmd = ucmd + ig * cs[i, Q_INTEG]
                    cs[i, Q_INTEG] = cs[i, Q_INTEG] + T * (r - xm)
                u = ucmd
                if delay:
                    u = cs[i, Q_UPREV]
                    cs[i, Q_UPREV] = ucmd
                if sat:
                    u = satv if u > satv else (-satv if u < -satv else u)
                if pwm:
                    # blocks.pwm_counts: sign(c)·floor(|c| + 0.5), clipped (rounded only below
                    # full scale, where floor's integer cannot overflow)
                    cc = u * _PWM_CPV
                    sg = 1.0 if cc > 0.0 else (-1.0 if cc < 0.0 else cc)
                    ac = abs(cc)
                    if ac < _PWM_MAX:
                        cc = sg * math.floor(ac + 0.5)
                    elif ac >= _PWM_MAX:
                        cc = sg * _PWM_MAX
                    u = cc / _PWM_CPV
                u_ctl = u
                if use_dz:
                    mag = abs(u) - co[i, C_DZ]
                    u = (1.0 if u > 0.0 else (-1.0 if u < 0.0 else u)) * (mag if mag > 0.0 else 0.0)
                U[l] = u
                if keep_u:
                    out_u[i, k] = u
                if abs(u) > cs[i, Q_PEAK]:
                    cs[i, Q_PEAK] = abs(u)
                if record:
                    out_meas[0, i, k] = xm
                    out_meas[1, i, k] = thm
                    out_meas[2, i, k] = fv
                    out_meas[3, i, k] = fw
                    out_meas[4, i, k] = ucmd
                    if s_echo >= 0:
                        out_meas[s_echo, i, k] = echo
                    if s_tilt >= 0:
                        out_meas[s_tilt, i, k] = cnt
                    if s_motor >= 0:
                        out_meas[s_motor, i, k] = th
                if vel == VEL_OBS:
                    cs[i, Q_XBAR] = (fx * obs[0] + fv * obs[1] + ft * obs[2] + fw * obs[3]
                                     ) + u_ctl * obs[16]
                    cs[i, Q_XBAR + 1] = (fx * obs[4] + fv * obs[5] + ft * obs[6] + fw * obs[7]
                                         ) + u_ctl * obs[17]
                    cs[i, Q_XBAR + 2] = (fx * obs[8] + fv * obs[9] + ft * obs[10]
                                         + fw * obs[11]) + u_ctl * obs[18]
                    cs[i, Q_XBAR + 3] = (fx * obs[12] + fv * obs[13] + ft * obs[14]
                                         + fw * obs[15]) + u_ctl * obs[19]
            if not live or k == N - 1:
                break
            if exact:
                for l in range(nl):
                    if not act[l]:
                        continue
                    z = zoh[g0 + l if nzoh > 1 else 0]
                    x, v, th, om, u = X[l], V[l], TH[l], OM[l], U[l]
                    X[l] = z[0] * x + z[1] * v + z[2] * th + z[3] * om + z[16] * u
                    V[l] = z[4] * x + z[5] * v + z[6] * th + z[7] * om + z[17] * u
                    TH[l] = z[8] * x + z[9] * v + z[10] * th + z[11] * om + z[18] * u
                    OM[l] = z[12] * x + z[13] * v + z[14] * th + z[15] * om + z[19] * u
                    THB[l] = TH[l]
            else:
                _advance_lanes(nl, act, X, V, TH, OM, THB, FALLEN, U, A, C, B, HALF, MUC, MUS,
                               tabs, h, m, nonlinear, friction, backlash, v_eps, S, W)
            if not beam_ends:
                continue
            for l in range(nl):
                if not (act[l] and abs(X[l]) > half_length):
                    continue
                # the spool left the beam: hold everything from here on (as one run does)
                i = g0 + l
                V[l] = 0.0
                act[l] = False
                fell[i] = k + 1
                x, th, om, thb, half = X[l], TH[l], OM[l], THB[l], HALF[l]
                if backlash:
                    d = th - thb
                    engaged = (d >= half * _EDGE and om > 0.0) or (d <= -half * _EDGE and om < 0.0)
                    wb = om if engaged else 0.0
                    tb = thb
                else:
                    wb, tb = om, th
                for kk in range(k + 1, N):
                    out_x[i, kk] = x
                    if keep_u:
                        out_u[i, kk] = 0.0
                    if record:
                        out_states[i, kk, 0] = x
                        out_states[i, kk, 1] = 0.0
                        out_states[i, kk, 2] = tb
                        out_states[i, kk, 3] = wb
                        for g in range(nsig):
                            out_meas[g, i, kk] = out_meas[g, i, k]
        for l in range(nl):
            i = g0 + l
            st[i, 0], st[i, 1], st[i, 2], st[i, 3], st[i, 4] = X[l], V[l], TH[l], OM[l], THB[l]


_LOCK = threading.RLock()
_START = threading.Lock()
_JIT = {}
_BACKGROUND = {}


def enabled():
    """Whether the compiled kernel runs in this process: numba is importable, ``BBLAB_NUMBA``
    is not ``0`` and the kernel is compiled.

    The process decides at its first run, and then keeps to it, so that its runs are
    repeatable bit for bit: with numba's cache of the kernel on disk (every session after the
    first on a machine), it loads it (a fraction of a second) and uses it; with no cache (the
    first session after installing or upgrading), it runs the numpy engine, the same
    computation to round-off, and compiles the kernel in a background thread for the next
    sessions, so that no run waits seconds for the compiler. :func:`warm` (or
    :func:`compiled`) switches a process to the kernel at once, compiling if need be.
    """
    if os.environ.get(ENV, "").strip().lower() in ("0", "false", "no", "off"):
        return False
    if _JIT.get("ready"):
        return True
    if _JIT.get("missing") or _BACKGROUND.get("numpy"):
        return False
    with _START:
        if _JIT.get("ready") or _BACKGROUND.get("numpy"):
            return bool(_JIT.get("ready"))
        if _decorated() is None:
            return False
        if _cache_is_fresh():
            return compiled() is not None
        _BACKGROUND["numpy"] = True
        # not a daemon: the interpreter waits for it at exit, so the cache gets written
        t = threading.Thread(target=_compile_in_background, daemon=False,
                             name="bblab-kernel-compile")
        _BACKGROUND["thread"] = t
        t.start()
        return False


def _cache_is_fresh():
    """Whether numba's cache holds the kernel for this source and CPU (numba's own index;
    True when that cannot be told, so that the kernel is compiled then, as without this)."""
    try:
        d = _JIT["run"]
        index = d._cache._cache_file._load_index()
        magic = d.targetctx.codegen().magic_tuple()
        return any(key[1] == magic for key in index)
    except Exception:  # another numba's internals: compile at first use
        return True


def _compile_in_background():
    try:
        _prime(_JIT)  # compiles and writes numba's cache; this process stays on numpy
    except Exception as e:  # a numba that cannot compile here
        import warnings

        warnings.warn(f"bblab: the compiled simulation kernel is unavailable ({e}); "
                      "the numpy engine runs", RuntimeWarning, stacklevel=2)


def _decorated():
    """The jitted (not yet compiled) functions, or None without numba."""
    if "run" in _JIT:
        return _JIT
    if _JIT.get("missing"):
        return None
    with _LOCK:
        if "run" in _JIT:
            return _JIT
        try:
            import numba
        except ImportError:
            _JIT["missing"] = True
            return None
        # contract: a*b + c may become one fused multiply-add (one rounding instead of two):
        # results move at round-off (1e-14 m in a batch), a batch runs ~18 % faster; nothing
        # else of fastmath (no reassociation, NaN and infinity kept), so runs stay repeatable
        jit = numba.njit(cache=True, nogil=True, error_model="numpy", fastmath={"contract"})
        g = globals()
        # callees first: a jitted function sees the jitted callees through the globals
        for name in ("_advance_lanes", "motor_table", "plant_step", "_scenarios"):
            g[name] = jit(g[name])
        _JIT["plant_step"] = g["plant_step"]
        _JIT["motor_table"] = g["motor_table"]
        _JIT["run"] = g["_scenarios"]
        return _JIT


def compiled():
    """The compiled functions (a dict), or None without numba.

    Compiles them (or loads them from numba's cache) now, in this thread, for the argument
    types :func:`bblab.simulate.engine.run_loop` and :class:`bblab.simulate.plant.Plant` pass,
    and switches this process to the kernel.
    """
    if _JIT.get("ready"):
        return _JIT
    if _decorated() is None:
        return None
    t = _BACKGROUND.get("thread")
    if t is not None:
        t.join()
    with _LOCK:
        if not _JIT.get("ready"):
            _prime(_JIT)
            _JIT["ready"] = True
    return _JIT


def _prime(J):
    """One tiny call of each function, with the argument types of run_loop and Plant."""
    n, N = 1, 2
    ip = np.zeros(N_INT, dtype=np.int64)
    ip[I_MODE], ip[I_SUB] = MODE_SPLIT, 1
    fp = np.zeros(N_FLOAT)
    fp[F_T] = 0.01
    co = np.zeros((n, N_CO))
    co[:, C_P] = 1.0
    J["run"](0, n, 0, N, N, ip, fp, co, np.zeros((1, 20)), np.zeros((n, N_ST)),
             np.zeros((n, N_CS)), np.zeros((1, N)), np.zeros((1, 1, 1)), np.zeros(36),
             np.zeros((n, N)), np.zeros((0, 0)), np.zeros((0, 0, 4)), np.zeros((0, 0, 0)),
             np.full(n, -1, dtype=np.int64))
    tabs = np.zeros((1, 3, 3))
    J["motor_table"](1.0, 0.01, 1, tabs[0])
    J["plant_step"](np.zeros(N_ST), np.zeros(N_CO), tabs, np.zeros(20), np.zeros(1),
                    np.ones(1, dtype=bool), np.empty((1, 3)), np.empty((1, 3)), 0.0, 0.01, 1,
                    False, True, False, False, 0.0)


def threads(n):
    """How many threads a batch of n scenarios uses: 1 below 64 scenarios, else the cores."""
    if n < 64:
        return 1
    try:
        cores = len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not Linux
        cores = os.cpu_count() or 1
    return max(1, min(cores, n // 32))


def run(k0, k1, N, ip, fp, co, zoh, st, cs, ref, noise, obs, out_x, out_u, out_states, out_meas,
        fell):
    """Samples k0 .. k1-1 of every scenario, split between :func:`threads` threads."""
    f = compiled()["run"]
    n = st.shape[0]
    nt = threads(n)
    args = (k0, k1, N, ip, fp, co, zoh, st, cs, ref, noise, obs, out_x, out_u, out_states,
            out_meas, fell)
    if nt == 1:
        f(0, n, *args)
        return
    bounds = np.linspace(0, n, nt + 1).astype(np.int64)
    workers = [threading.Thread(target=f, args=(int(bounds[j]), int(bounds[j + 1]), *args))
               for j in range(1, nt)]
    for w in workers:
        w.start()
    f(int(bounds[0]), int(bounds[1]), *args)
    for w in workers:
        w.join()


def warm():
    """Compile the kernel now (or load it from numba's cache) and use it in this process.

    The first time on a machine this compiles (a few seconds, once: the machine code is
    cached); a setup script can call it (``python -c "import bblab.simulate.kernel as k;
    k.warm()"``), so that even the first session uses the kernel.

    Returns
    -------
    float or None
        Seconds it took, or None without numba (or with ``BBLAB_NUMBA=0``).
    """
    import time

    t0 = time.perf_counter()
    if os.environ.get(ENV, "").strip().lower() in ("0", "false", "no", "off"):
        return None
    if compiled() is None:
        return None
    return time.perf_counter() - t0

