"""The compiled reference of the bench: the fuzzy FL closed loop as a C loop.

A peer, not part of the engine: a structure-of-arrays C program of the same closed loop as
the batch engine (RK4 plant with the excitation from a table of sin(Omega tau), controller
every ``decimation`` steps: s = k1 e' + k0 e, branch-free rule interpolation
r = sum_j [s >= C_j], w = clamp((s - C_r) / (C_r+1 - C_r), 0, 1),
d_hat = (1 - w) D_r + w D_r+1, u = sat(-f_hat - k0 e - k1 e' - d_hat), max |e| streamed over
the last half), built at bench time with the system ``cc -O3 -march=native`` into a
temporary directory and run on one core. It prints the nanoseconds per scenario-step of the
loop and x_final of every scenario (to compare with the engine: -O3 may contract a*b + c
into fused multiply-adds, so the last bits may differ).
"""

import os
import shutil
import subprocess
import tempfile
from typing import Optional, Sequence

import numpy as np

C_SOURCE = r'''
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <time.h>

static double g(double x, double th1, double a2, double a3, double bb) {
    double r = sqrt(x * x + bb), eps = r - 1.0, e2 = eps * eps;
    return x * (eps * (th1 + e2 * (-a2 + a3 * e2))) / r;
}

int main(int argc, char **argv) {
    /* M N n_dec h omega theta gamma xi b a2 a3 x0 v0 lam th_h a2_h a3_h b_h xi_h x_d u_max
       then n_rules, centres, outputs */
    int a = 1;
    long M = atol(argv[a++]), N = atol(argv[a++]), n_dec = atol(argv[a++]);
    double h = atof(argv[a++]), om = atof(argv[a++]), th = atof(argv[a++]);
    double gam = atof(argv[a++]), xi = atof(argv[a++]), b = atof(argv[a++]);
    double a2 = atof(argv[a++]), a3 = atof(argv[a++]), x0 = atof(argv[a++]);
    double v0 = atof(argv[a++]), lam = atof(argv[a++]), th_h = atof(argv[a++]);
    double a2_h = atof(argv[a++]), a3_h = atof(argv[a++]), b_h = atof(argv[a++]);
    double xi_h = atof(argv[a++]), x_d = atof(argv[a++]), u_max = atof(argv[a++]);
    int R = atoi(argv[a++]);
    double C[64], D[64];
    for (int j = 0; j < R; j++) C[j] = atof(argv[a++]);
    for (int j = 0; j < R; j++) D[j] = atof(argv[a++]);
    double *x = malloc(M * sizeof *x), *v = malloc(M * sizeof *v), *u = malloc(M * sizeof *u);
    double *gm = malloc(M * sizeof *gm), *emax = malloc(M * sizeof *emax);
    double *s0 = malloc(N * sizeof *s0), *s1 = malloc(N * sizeof *s1);
    double *s2 = malloc(N * sizeof *s2);
    for (long k = 0; k < N; k++) {
        double t = k * h;
        s0[k] = sin(om * t); s1[k] = sin(om * (t + 0.5 * h)); s2[k] = sin(om * (t + h));
    }
    for (long i = 0; i < M; i++) { x[i] = x0; v[i] = v0; u[i] = 0; gm[i] = gam; emax[i] = 0; }
    double k0 = lam * lam, k1 = 2.0 * lam, th1 = th - 1.0, bb = b * b;
    double th1_h = th_h - 1.0, bb_h = b_h * b_h, hh = 0.5 * h, h6 = h / 6.0;
    struct timespec t0, t1;
    clock_gettime(CLOCK_MONOTONIC, &t0);
    for (long k = 0; k < N; k++) {
        if (k >= N / 2)
            for (long i = 0; i < M; i++) emax[i] = fmax(emax[i], fabs(x[i] - x_d));
        if (k % n_dec == 0)
            for (long i = 0; i < M; i++) {
                double e = x[i] - x_d, ed = v[i], s = k1 * ed + k0 * e;
                int r = 0;
                for (int j = 1; j < R - 1; j++) r += s >= C[j];
                double w = (s - C[r]) / (C[r + 1] - C[r]);
                w = fmin(fmax(w, 0.0), 1.0);
                double d_hat = (1.0 - w) * D[r] + w * D[r + 1];
                double f_hat = -xi_h * v[i] - g(x[i], th1_h, a2_h, a3_h, bb_h);
                double ui = -f_hat - k0 * e - k1 * ed - d_hat;
                u[i] = fmin(fmax(ui, -u_max), u_max);
            }
        if (k < N - 1) {
            double f0 = s0[k], f1 = s1[k], f2 = s2[k];
            for (long i = 0; i < M; i++) {
                double X = x[i], V = v[i], U = u[i], G = gm[i];
                double k1v = G * f0 - xi * V - g(X, th1, a2, a3, bb) + U;
                double x2 = X + hh * V, v2 = V + hh * k1v;
                double k2v = G * f1 - xi * v2 - g(x2, th1, a2, a3, bb) + U;
                double x3 = X + hh * v2, v3 = V + hh * k2v;
                double k3v = G * f1 - xi * v3 - g(x3, th1, a2, a3, bb) + U;
                double x4 = X + h * v3, v4 = V + h * k3v;
                double k4v = G * f2 - xi * v4 - g(x4, th1, a2, a3, bb) + U;
                x[i] = X + h6 * (V + 2.0 * v2 + 2.0 * v3 + v4);
                v[i] = V + h6 * (k1v + 2.0 * k2v + 2.0 * k3v + k4v);
            }
        }
    }
    clock_gettime(CLOCK_MONOTONIC, &t1);
    double ns = ((t1.tv_sec - t0.tv_sec) * 1e9 + (t1.tv_nsec - t0.tv_nsec)) / ((double)M * N);
    printf("%.6f\n", ns);
    for (long i = 0; i < M; i++) printf("%.17g %.17g\n", x[i], emax[i]);
    return 0;
}
'''


def compiler() -> Optional[str]:
    """Return the system C compiler (``cc``, else ``gcc``/``clang``), or None."""
    for name in ('cc', 'gcc', 'clang'):
        path = shutil.which(name)
        if path:
            return path
    return None


def run_reference(plant, controller, periods: float, scenarios: int,
                  flags: Sequence[str] = ('-O3', '-march=native')) -> dict:
    """Build the C loop in a temporary directory and run ``scenarios`` copies of the case.

    Returns ns_per_scenario_step (the loop alone, one core), the compiler and flags, and
    x_final, max_abs_error of scenario 0 (to set beside the engine's).
    """
    from truss_plant.core.model import decimation
    cc = compiler()
    if cc is None:
        raise RuntimeError('no C compiler (cc, gcc or clang) on PATH')
    t, c = plant.truss, controller
    n = plant.steps_for_periods(periods)
    n_dec = decimation(plant.plant_rate_factor, c.control_rate_factor)
    with tempfile.TemporaryDirectory(prefix='truss_c_peer_') as tmp:
        src, exe = os.path.join(tmp, 'loop.c'), os.path.join(tmp, 'loop')
        with open(src, 'w', encoding='utf-8') as f:
            f.write(C_SOURCE)
        subprocess.run([cc, *flags, '-o', exe, src, '-lm'], check=True, capture_output=True,
                       timeout=120)
        values = [scenarios, n, n_dec, plant.step_size, t.omega, t.theta, t.gamma, t.xi, t.b,
                  t.alpha2, t.alpha3, *plant.initial_state, c.lam, c.theta, c.alpha2_hat,
                  c.alpha3_hat, c.b, c.xi, c.x_desired[0], c.force_limit,
                  len(c.fuzzy_centers), *c.fuzzy_centers, *c.fuzzy_outputs]
        proc = subprocess.run(
            [exe, *(repr(float(v)) if isinstance(v, float) else str(v) for v in values)],
            capture_output=True, text=True, check=True, timeout=3600)
    lines = proc.stdout.split('\n')
    finals = np.array([[float(v) for v in line.split()] for line in lines[1:] if line])
    return {'ns_per_scenario_step': float(lines[0]), 'compiler': cc, 'flags': list(flags),
            'scenarios': scenarios, 'steps': n, 'x_final_0': float(finals[0, 0]),
            'max_abs_error_0': float(finals[0, 1])}
