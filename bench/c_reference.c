/* A C statement of the kernel's DP5 loop, for bench/bench_kernel.py: how fast plain C is.
 *
 * The same algorithm as gear_rig_sim/model/kernel.py `advance` with the DP5 scheme: cos/sin of
 * the mesh and excitation angles once per step, rotated to the stage times; k(t) from its
 * Fourier terms by the angle-addition recurrence; the same window sums. No fault checks beyond
 * the DTE limit. The parameter-vector indices (P_*) come from the kernel as -D flags, so the
 * layout is not copied here.
 *
 * stdin: n_steps, P_SIZE parameter values, 6 state values, phase, fm (whitespace separated).
 * stdout: the 6 final state values, the sum of squared DTE steps, DTE min and max, the steps
 * with the teeth apart, and the loop's wall time (s).
 */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <time.h>

#ifndef P_SIZE
#error "compile with the kernel's P_* indices as -D flags (bench_kernel.py does)"
#endif

static const double TWO_PI = 6.283185307179586;

static inline double stiffness_at(double cm, double sm, const double *p) {
    double k = p[P_K0], cr = cm, sr = sm;
    int n = (int)p[P_NHARM];
    for (int r = 0; r < n; r++) {
        k += p[P_HARM + r] * cr + p[P_HARM + MAX_HARMONICS + r] * sr;
        double c2 = cr * cm - sr * sm, s2 = sr * cm + cr * sm;
        cr = c2;
        sr = s2;
    }
    return k;
}

static inline double clutch_torque(double rel, double rate, double kc, double cc, int clamp) {
    if (rel > 0.0) {
        double t = kc * rel + cc * rate;
        return (clamp && t < 0.0) ? 0.0 : t;
    }
    return 0.0;
}

static inline void rhs(const double *y, double cm, double sm, double ce, double se, double w_exc,
                       const double *p, double *dy) {
    double r1 = p[P_R1], r2 = p[P_R2], b = p[P_HALF_B];
    double dte = r1 * y[0] - r2 * y[1], ddte = r1 * y[3] - r2 * y[4];
    double beta = 0.0;
    int touching = 0;
    if (dte > b) { beta = dte - b; touching = 1; }
    else if (dte < -b) { beta = dte + b; touching = 1; }
    double force = stiffness_at(cm, sm, p) * beta;
    if (touching || p[P_DAMP_GAP] > 0.5) force += p[P_C] * ddte;
    double ripple = w_exc * w_exc * se;
    int clamp = p[P_CLAMP] > 0.5;
    double a1, a2, ao;
    if (p[P_CLUTCH_IN] > 0.5) {
        double qi = p[P_THETA_I] * se, wi = p[P_THETA_I] * w_exc * ce;
        double tc1 = clutch_torque(qi - y[0], wi - y[3], p[P_KC], p[P_CC1], clamp);
        a1 = (tc1 - r1 * force) / p[P_J1];
    } else {
        a1 = (p[P_TI] - r1 * force) / p[P_J1] - p[P_THETA_I] * ripple;
    }
    if (p[P_CLUTCH_OUT] > 0.5) {
        double tc2 = clutch_torque(y[1] - y[2], y[4] - y[5], p[P_KC], p[P_CC2], clamp);
        a2 = (r2 * force - tc2) / p[P_J2];
        ao = (tc2 - p[P_TO]) / p[P_JO] - p[P_THETA_O] * ripple;
    } else {
        a2 = (r2 * force - p[P_TO]) / p[P_J2] - p[P_THETA_O] * ripple;
        ao = a2;
    }
    dy[0] = y[3]; dy[1] = y[4]; dy[2] = y[5];
    dy[3] = a1; dy[4] = a2; dy[5] = ao;
}

/* Dormand-Prince 5(4), 5th-order solution propagated */
static const double A[6][5] = {
    {0},
    {1.0 / 5},
    {3.0 / 40, 9.0 / 40},
    {44.0 / 45, -56.0 / 15, 32.0 / 9},
    {19372.0 / 6561, -25360.0 / 2187, 64448.0 / 6561, -212.0 / 729},
    {9017.0 / 3168, -355.0 / 33, 46732.0 / 5247, 49.0 / 176, -5103.0 / 18656}};
static const double B[6] = {35.0 / 384, 0.0, 500.0 / 1113, 125.0 / 192, -2187.0 / 6784, 11.0 / 84};
static const double C[6] = {0.0, 1.0 / 5, 3.0 / 10, 4.0 / 5, 8.0 / 9, 1.0};

int main(void) {
    long n;
    double p[P_SIZE], y[6], phase, fm;
    if (scanf("%ld", &n) != 1) return 2;
    for (int i = 0; i < P_SIZE; i++) if (scanf("%lf", &p[i]) != 1) return 2;
    for (int i = 0; i < 6; i++) if (scanf("%lf", &y[i]) != 1) return 2;
    if (scanf("%lf %lf", &phase, &fm) != 2) return 2;

    double dt = p[P_DT], teeth = p[P_TEETH], exc_k = TWO_PI * p[P_ORDER] / teeth;
    double rot[6][4];
    for (int j = 0; j < 6; j++) {
        rot[j][0] = cos(TWO_PI * C[j] * fm * dt);
        rot[j][1] = sin(TWO_PI * C[j] * fm * dt);
        rot[j][2] = cos(exc_k * C[j] * fm * dt);
        rot[j][3] = sin(exc_k * C[j] * fm * dt);
    }
    double last = p[P_R1] * y[0] - p[P_R2] * y[1], sum_d2 = 0.0, dmin = INFINITY, dmax = -INFINITY;
    long separated = 0;

    struct timespec t0, t1;
    clock_gettime(CLOCK_MONOTONIC, &t0);
    for (long i = 0; i < n; i++) {
        double th = TWO_PI * phase;
        double cm = cos(th), sm = sin(th), ce = cos(exc_k * phase), se = sin(exc_k * phase);
        double w_exc = exc_k * fm;
        double k[6][6], ys[6];
        for (int s = 0; s < 6; s++) {
            for (int d = 0; d < 6; d++) {
                double acc = y[d];
                for (int j = 0; j < s; j++) acc += dt * A[s][j] * k[j][d];
                ys[d] = acc;
            }
            double a = rot[s][0], b = rot[s][1], c = rot[s][2], e = rot[s][3];
            rhs(ys, cm * a - sm * b, sm * a + cm * b, ce * c - se * e, se * c + ce * e, w_exc, p,
                k[s]);
        }
        double yn[6];
        for (int d = 0; d < 6; d++) {
            double acc = y[d];
            for (int s = 0; s < 6; s++) acc += dt * B[s] * k[s][d];
            yn[d] = acc;
        }
        double dte = p[P_R1] * yn[0] - p[P_R2] * yn[1];
        if (!(fabs(dte) < p[P_DTE_LIMIT])) { fprintf(stderr, "fault at step %ld\n", i); return 1; }
        for (int d = 0; d < 6; d++) y[d] = yn[d];
        phase += fm * dt;
        if (phase >= teeth) phase -= teeth;
        double dd = dte - last;
        last = dte;
        sum_d2 += dd * dd;
        if (dte < dmin) dmin = dte;
        if (dte > dmax) dmax = dte;
        if (fabs(dte) <= p[P_HALF_B]) separated++;
    }
    clock_gettime(CLOCK_MONOTONIC, &t1);
    double wall = (t1.tv_sec - t0.tv_sec) + 1e-9 * (t1.tv_nsec - t0.tv_nsec);
    for (int d = 0; d < 6; d++) printf("%.17g ", y[d]);
    printf("%.17g %.17g %.17g %ld %.9f\n", sum_d2, dmin, dmax, separated, wall);
    return 0;
}
