"""The compiled peers of the bench: the fuzzy FL closed loop of the batch engine as C loops.

Peers, not part of the engine. Two structure-of-arrays C programs of the loop the batch
kernel runs on the paper's fuzzy case (RK4 plant with the excitation from a table of
sin(Omega tau), the controller every ``decimation`` steps, every operation in the order of
the scalar core, so that every scenario agrees with the engine bit for bit):

- the **peer** does the kernel's work: distinct scenarios (gamma, alpha2, alpha3 per
  scenario, drawn as the Monte Carlo study draws them), the divergence test of every sample
  and the same metrics (max |e|, the snap-through count, rms error, rms and max force);
- the **floor** keeps only what the law needs and max |e|: the lower reference, written for
  the compiler.

Both are built at bench time with the system C compiler into a temporary directory and run
on one core; each times the whole computation, its sin table and arrays included (no file
I/O), as the bench times the engine's whole ``simulate_batch`` call. :data:`FAIR_FLAGS`
let the compiler vectorize (``-fno-math-errno``: sqrt need not set errno) and keep IEEE
rounding as numpy's (``-ffp-contract=off``: no fused multiply-add); :data:`UNFAIR_FLAGS`,
the bench's earlier build, is kept as a labelled extra row.
"""

import contextlib
from dataclasses import dataclass
import os
import shutil
import subprocess
import tempfile
from typing import Dict, List, Optional, Sequence

import numpy as np

FAIR_FLAGS = ('-O3', '-march=native', '-fno-math-errno', '-ffp-contract=off')
UNFAIR_FLAGS = ('-O3', '-march=native')
SPREADS = {'alpha2': 0.2, 'alpha3': 0.2, 'gamma': 0.2, 'xi': 0.0}   # the drawn parameters
OUTPUTS = ('x_final', 'x_dot_final', 'max_abs_error', 'snap_through_count', 'rms_error',
           'rms_force', 'max_abs_force', 'diverged_at', 'mean_error')

C_SOURCE = r'''
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <time.h>

#define RMAX 16     /* rules at most: the rule loop has a fixed trip count, unrolled */
#define BLOCK 1024  /* scenarios run together, as the engine's chunk of simulate_batch */

/* g(x) of truss_plant.core.model.restoring_force, in its order of operations */
static inline double g(double x, double th1, double a2, double a3, double bb) {
    double r = sqrt(x * x + bb), eps = r - 1.0, e2 = eps * eps;
    return x * (eps * (th1 + e2 * (-a2 + a3 * e2))) / r;
}

static double now_ns(void) {
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return t.tv_sec * 1e9 + t.tv_nsec;
}

/* hot: GCC takes main for code run once and would leave its loops scalar */
__attribute__((hot)) int main(int argc, char **argv) {
    if (argc != 3) { fprintf(stderr, "usage: peer INPUT OUTPUT\n"); return 2; }
    FILE *in = fopen(argv[1], "rb");
    if (!in) { perror(argv[1]); return 2; }
    long hd[4];         /* M, N, n_dec, R */
    double sh[13];      /* h omega theta xi b lam th_h a2_h a3_h b_h xi_h x_d u_max */
    if (fread(hd, sizeof hd, 1, in) != 1 || fread(sh, sizeof sh, 1, in) != 1) return 2;
    long M = hd[0], N = hd[1], n_dec = hd[2], R = hd[3];
    double h = sh[0], om = sh[1], th = sh[2], xi = sh[3], b = sh[4], lam = sh[5];
    double th_h = sh[6], a2_h = sh[7], a3_h = sh[8], b_h = sh[9], xi_h = sh[10];
    double x_d = sh[11], u_max = sh[12];
    if (R < 2 || R > RMAX) { fprintf(stderr, "peer: 2 to %d rules\n", RMAX); return 2; }
    double C[RMAX] = {0}, D[RMAX] = {0};
    double *gm = malloc(M * sizeof *gm), *a2 = malloc(M * sizeof *a2);
    double *a3 = malloc(M * sizeof *a3), *x = malloc(M * sizeof *x), *v = malloc(M * sizeof *v);
    if (fread(C, sizeof *C, R, in) != (size_t)R || fread(D, sizeof *D, R, in) != (size_t)R
        || fread(gm, sizeof *gm, M, in) != (size_t)M || fread(a2, sizeof *a2, M, in) != (size_t)M
        || fread(a3, sizeof *a3, M, in) != (size_t)M || fread(x, sizeof *x, M, in) != (size_t)M
        || fread(v, sizeof *v, M, in) != (size_t)M) return 2;
    fclose(in);

    double t0 = now_ns();                   /* the whole computation: tables included */
    double *s0 = malloc(N * sizeof *s0), *s1 = malloc(N * sizeof *s1);
    double *s2 = malloc(N * sizeof *s2), *u = malloc(M * sizeof *u);
    double *emax = malloc(M * sizeof *emax);
#ifndef FLOOR
    double *emin = malloc(M * sizeof *emin), *se = malloc(M * sizeof *se);
    double *se2 = malloc(M * sizeof *se2), *su2 = malloc(M * sizeof *su2);
    double *umax = malloc(M * sizeof *umax), *snaps = malloc(M * sizeof *snaps);
    double *div = malloc(M * sizeof *div), *neg0 = malloc(M * sizeof *neg0);
    double *seen = malloc(M * sizeof *seen);
#endif
    double hh = 0.5 * h, h6 = h / 6.0;
    for (long k = 0; k < N; k++) {          /* excitation_values */
        double t = k * h;
        s0[k] = sin(om * t); s1[k] = sin(om * (t + hh)); s2[k] = sin(om * (t + h));
    }
    for (long i = 0; i < M; i++) {
        u[i] = 0.0;
#ifdef FLOOR
        emax[i] = 0.0;
#else
        emax[i] = -INFINITY; emin[i] = INFINITY; se[i] = se2[i] = su2[i] = umax[i] = 0.0;
        snaps[i] = 0.0; div[i] = (double)N; neg0[i] = x[i] < 0.0; seen[i] = x[i] != 0.0;
#endif
    }
    double k0 = lam * lam, k1 = 2.0 * lam, th1 = th - 1.0, bb = b * b;
    double th1_h = th_h - 1.0, bb_h = b_h * b_h;
    long half = N / 2;
    for (long b0 = 0; b0 < M; b0 += BLOCK) {   /* the engine's chunks (simulate_batch) */
    long b1 = b0 + BLOCK < M ? b0 + BLOCK : M;
        for (long k = 0; k < N; k++) {
#ifdef FLOOR
            if (k >= half)
                for (long i = b0; i < b1; i++) {
                    double a = fabs(x[i] - x_d);
                    emax[i] = a > emax[i] ? a : emax[i];
                }
#else
            double kd = (double)k;
            for (long i = b0; i < b1; i++) {      /* divergence test and snap-through count */
                double X = x[i];
                double within = (fabs(X) <= 100.0) & (fabs(v[i]) <= 1.0e4);
                double cand = kd + N * within;
                div[i] = div[i] < cand ? div[i] : cand;
                double nz = X != 0.0, ng = X < 0.0;
                snaps[i] += nz * seen[i] * (ng != neg0[i]);
                neg0[i] = nz != 0.0 ? ng : neg0[i];
                seen[i] = nz != 0.0 ? 1.0 : seen[i];
            }
            if (k >= half)
                for (long i = b0; i < b1; i++) {
                    double e = x[i] - x_d;
                    se[i] += e;
                    emax[i] = e > emax[i] ? e : emax[i];
                    emin[i] = e < emin[i] ? e : emin[i];
                    se2[i] += e * e;
                }
#endif
            if (k % n_dec == 0) {
#ifndef FLOOR
                long last = k + n_dec < N - 1 ? k + n_dec : N - 1;
                double held = (double)(last - (k + 1 > half ? k + 1 : half) + 1);
#endif
                for (long i = b0; i < b1; i++) {  /* fuzzy FL: eq. lawfuzzy, saturated */
                    double e = x[i] - x_d, ed = v[i] - 0.0, s = k1 * ed + k0 * e;
                    long r = 0;
#pragma GCC unroll 16
                    for (long j = 1; j < RMAX - 1; j++) r += (j < R - 1) & !(s < C[j]);
                    double w = (s - C[r]) / (C[r + 1] - C[r]);
                    w = w < 0.0 ? 0.0 : (w > 1.0 ? 1.0 : w);
                    double d_hat = (1.0 - w) * D[r] + w * D[r + 1];
                    double f_hat = -xi_h * v[i] - g(x[i], th1_h, a2_h, a3_h, bb_h);
                    double ui = -f_hat - k0 * e - k1 * ed - d_hat;
                    double sat = ui < -u_max ? -u_max : (ui > u_max ? u_max : ui);
                    ui = ui - ui == 0.0 ? sat : 0.0;          /* not finite: the safe command */
                    u[i] = ui;
#ifndef FLOOR
                    double a = fabs(ui);
                    su2[i] += held > 0 ? held * (ui * ui) : 0.0;
                    umax[i] = held > 0 && a > umax[i] ? a : umax[i];
#endif
                }
            }
            if (k < N - 1) {                    /* rk4_step_forced */
                double f0 = s0[k], f1 = s1[k], f2 = s2[k];
                for (long i = b0; i < b1; i++) {
                    double X = x[i], V = v[i], U = u[i], G = gm[i], A2 = a2[i], A3 = a3[i];
                    double k1v = G * f0 - xi * V - g(X, th1, A2, A3, bb) + U;
                    double x2 = X + hh * V, v2 = V + hh * k1v;
                    double k2v = G * f1 - xi * v2 - g(x2, th1, A2, A3, bb) + U;
                    double x3 = X + hh * v2, v3 = V + hh * k2v;
                    double k3v = G * f1 - xi * v3 - g(x3, th1, A2, A3, bb) + U;
                    double x4 = X + h * v3, v4 = V + h * k3v;
                    double k4v = G * f2 - xi * v4 - g(x4, th1, A2, A3, bb) + U;
                    x[i] = X + h6 * (V + 2.0 * v2 + 2.0 * v3 + v4);
                    v[i] = V + h6 * (k1v + 2.0 * k2v + 2.0 * k3v + k4v);
                }
            }
        }
    }
    double count = (double)(N - half);
    double *res = malloc(M * 9 * sizeof *res);
    for (long i = 0; i < M; i++) {
        double *o = res + 9 * i;
        o[0] = x[i]; o[1] = v[i];
#ifdef FLOOR
        o[2] = emax[i]; o[3] = o[4] = o[5] = o[6] = o[7] = o[8] = NAN;
        (void)count;
#else
        o[2] = fmax(emax[i], -emin[i]); o[3] = snaps[i]; o[4] = sqrt(se2[i] / count);
        o[5] = sqrt(su2[i] / count); o[6] = umax[i]; o[7] = div[i]; o[8] = se[i] / count;
#endif
    }
    double t1 = now_ns();
    printf("%.6f\n", (t1 - t0) / ((double)M * N));
    FILE *out = fopen(argv[2], "wb");
    if (!out || fwrite(res, sizeof *res, 9 * M, out) != (size_t)(9 * M)) return 2;
    fclose(out);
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


def draw(plant, scenarios: int, seed: int = 1) -> Dict[str, np.ndarray]:
    """Return gamma, alpha2, alpha3 of ``scenarios`` scenarios, as the Monte Carlo draws them.

    :func:`truss_studies.sweep.monte_carlo.draw_scenarios` with +-20 % on alpha2, alpha3 and
    gamma around the paper case (xi kept).
    """
    from truss_studies.sweep.monte_carlo import draw_scenarios
    drawn = draw_scenarios(plant, SPREADS, seed, scenarios, slice(0, scenarios))
    return {k: drawn[k] for k in ('gamma', 'alpha2', 'alpha3')}


@contextlib.contextmanager
def built(flags: Sequence[str] = FAIR_FLAGS, floor: bool = False):
    """Build a C peer (the floor with ``floor``) in a temporary directory; yield a Peer.

    Raises RuntimeError without a C compiler, CalledProcessError if the build fails.
    """
    cc = compiler()
    if cc is None:
        raise RuntimeError('no C compiler (cc, gcc or clang) on PATH')
    flags = list(flags) + (['-DFLOOR'] if floor else [])
    with tempfile.TemporaryDirectory(prefix='truss_c_peer_') as tmp:
        src, exe = os.path.join(tmp, 'loop.c'), os.path.join(tmp, 'loop')
        with open(src, 'w', encoding='utf-8') as f:
            f.write(C_SOURCE)
        subprocess.run([cc, *flags, '-o', exe, src, '-lm'], check=True, capture_output=True,
                       timeout=120)
        yield Peer(exe, cc, flags, tmp)


@dataclass(frozen=True)
class Peer:
    """A built C peer: its executable, the compiler and flags, a directory for its files."""

    exe: str
    compiler: str
    flags: List[str]
    workdir: str

    def run(self, plant, controller, periods: float, drawn: Dict[str, np.ndarray]) -> dict:
        """Run the peer on the scenarios ``drawn`` of the case.

        Parameters
        ----------
        plant, controller : PlantConfig, ControllerConfig
            The case (mode fuzzy); each scenario takes gamma, alpha2, alpha3 from ``drawn``.
        periods : float
            Forcing periods.
        drawn : dict of ndarray
            gamma, alpha2, alpha3, shape (M,) each (:func:`draw`); optionally
            initial_state, shape (M, 2) (else the case's).

        Returns
        -------
        dict
            ``ns_per_scenario_step`` (the whole computation, one core) and ``outputs``: an
            array per name of :data:`OUTPUTS` (NaN where the floor does not compute it).
        """
        from truss_plant.core.model import decimation
        t, c = plant.truss, controller
        m = len(drawn['gamma'])
        n = plant.steps_for_periods(periods)
        n_dec = decimation(plant.plant_rate_factor, c.control_rate_factor)
        header = np.array([m, n, n_dec, len(c.fuzzy_centers)], dtype=np.int64)
        shared = np.array([plant.step_size, t.omega, t.theta, t.xi, t.b, c.lam, c.theta,
                           c.alpha2_hat, c.alpha3_hat, c.b, c.xi, c.x_desired[0],
                           c.force_limit])
        columns = [np.asarray(c.fuzzy_centers, dtype=float),
                   np.asarray(c.fuzzy_outputs, dtype=float),
                   drawn['gamma'], drawn['alpha2'], drawn['alpha3'],
                   *np.broadcast_to(drawn.get('initial_state', plant.initial_state),
                                    (m, 2)).T.astype(float)]
        inp, outp = os.path.join(self.workdir, 'in.bin'), os.path.join(self.workdir, 'out.bin')
        with open(inp, 'wb') as f:
            for a in [header, shared, *columns]:
                f.write(np.ascontiguousarray(a, dtype=a.dtype).tobytes())
        proc = subprocess.run([self.exe, inp, outp], capture_output=True, text=True,
                              check=True, timeout=3600)
        result = np.fromfile(outp, dtype=np.float64).reshape(m, len(OUTPUTS))
        return {'ns_per_scenario_step': float(proc.stdout.split()[0]),
                'outputs': dict(zip(OUTPUTS, result.T))}


def engine_outputs(result, plant, periods: float) -> Dict[str, np.ndarray]:
    """Return the values of :data:`OUTPUTS` of the batch engine's BatchResult of a run.

    As the peers report them: diverged_at is the first sample beyond the divergence bound,
    else the number of samples of ``periods``.
    """
    m = result.metrics
    steps = np.round(np.nan_to_num(m['diverged_tau']) / plant.step_size)
    values = dict(m, x_dot_final=result.final_state[:, 1],
                  diverged_at=np.where(m['diverged'], steps, plant.steps_for_periods(periods)))
    return {k: np.asarray(values[k], dtype=float) for k in OUTPUTS}


def disagreements(engine: Dict[str, np.ndarray], peer: Dict[str, np.ndarray],
                  steps: int) -> dict:
    """Return, per output of :data:`OUTPUTS`, how many scenarios differ, bit for bit.

    The peers sum in the kernel's order, so the sums (rms, mean) agree to the last bit too.
    diverged_at over every scenario; the other outputs over those that did not diverge (for
    one that did, the engine reports the part before, the peers step on in NaN). Outputs a
    peer does not compute (all NaN) are left out.
    """
    kept = engine['diverged_at'] == steps
    counts = {}
    for k in OUTPUTS:
        if np.isnan(peer[k]).all():
            continue
        rows = slice(None) if k == 'diverged_at' else kept
        a, b = engine[k][rows], peer[k][rows]
        counts[k] = int((~((a == b) | (np.isnan(a) & np.isnan(b)))).sum())
    return counts
