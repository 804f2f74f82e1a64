/*
 * The T–S fuzzy PDC controller, eq. (10) (physics only; FMI in fmi2_glue.c). One FMU per design.
 *
 * Inputs x = [x_d, dx_d, phi, dphi]; outputs u = -sum_r h_r(s(x)) K[r,:] x, V = x^T Q x, in_box
 * (|phi| <= phi_max and |dphi| <= dphi_max) and in_region (V <= c_star in the box: the certified set), all
 * from the current inputs (direct feedthrough), computed when
 * read. Premises s = (1/(m0 + m1 sin^2 phi), cos phi, sin(phi)/phi, dphi sin phi), each clipped to
 * [s_min[k], s_max[k]]; rule r = 1 + 8 b1 + 4 b2 + 2 b3 + b4 weighs prod_k w_k,b_k with
 * w_k0 = (s_max - s)/(s_max - s_min), w_k1 = 1 - w_k0.
 * The operations and their order are those of ipoc_cosim/memberships.py (premises_scalar, sinc,
 * memberships_scalar) and ipoc_cosim/pdc.py (pdc_scalar, lyapunov_scalar): bit-identical with the same libm.
 * Compiled with MODEL_KIND_FUZZY (config.h of a fuzzy-Lyapunov controller), the same file is that law:
 * u = -sum_j h_j G[j,:] Z(phi)^-1 x and V = x^T Z(phi)^-1 x, Z(phi) = w0(phi) Z_a + w1(phi) Z_b solved by Cholesky
 * in the order of ipoc_cosim/fuzzy_lyapunov.py (fuzzy_law_scalar, _solve4).
 */
#include "fp_strict.h"

#include <math.h>

#include "model.h"

#define PI_HALF 1.5707963267948966 /* 0.5 * math.pi, the same double */

enum { STALE_U = 1u, STALE_V = 2u, STALE_BOX = 4u, STALE_REGION = 8u };

#if defined(MODEL_KIND_FUZZY)
/* The fuzzy-Lyapunov law (interface kind "fuzzy"): G[j,c] in K's place, Z(phi) = w0 Z_a + w1 Z_b in Q's. */
#define K_AT(r, row, col) ((r)[VR_G_1_1 + 4 * (row) + (col)])
#define ZA_AT(r, i, j) ((r)[VR_Z_a_1_1 + 4 * (i) + (j)])
#define ZB_AT(r, i, j) ((r)[VR_Z_b_1_1 + 4 * (i) + (j)])
#else
#define K_AT(r, row, col) ((r)[VR_K_1_1 + 4 * (row) + (col)])
#endif
#define S_MIN(r, k) ((r)[VR_s_min_1 + (k)])
#define S_MAX(r, k) ((r)[VR_s_max_1 + (k)])
#define Q_AT(r, i, j) ((r)[VR_Q_1_1 + 4 * (i) + (j)])

void model_reset(Instance *inst) { (void)inst; }

/* sin(phi)/phi, exact at 0 and accurate near it (memberships.sinc). */
static double sinc(double phi)
{
    if (fabs(phi) < 1e-4) {
        const double p2 = phi * phi;
        return 1.0 - p2 / 6.0 + p2 * p2 / 120.0;
    }
    return sin(phi) / phi;
}

static const char *const PREMISES[4] = {"1/(m0 + m1 sin^2 phi)", "cos phi", "sin(phi)/phi", "dphi sin phi"};

/* The 16 rule weights h at the inputs (memberships_scalar); a premise clipped to its bounds is logged (logAll). */
static void rule_weights(Instance *inst, const double *r, double h[16])
{
    const double x_d = r[VR_x_d], dx_d = r[VR_dx_d], phi = r[VR_phi], dphi = r[VR_dphi];
    const double sn = sin(phi);
    double s[4];
    s[0] = 1.0 / (r[VR_m0] + r[VR_m1] * sn * sn);
    s[1] = cos(phi);
    s[2] = sinc(phi);
    s[3] = dphi * sn;
    double w0[4], w1[4];
    for (int k = 0; k < 4; ++k) {
        const double lo = S_MIN(r, k), hi = S_MAX(r, k);
        double v = s[k];
        if (v < lo)
            v = lo;
        else if (v > hi)
            v = hi;
        if (v != s[k])
            instance_log(inst, LOG_logAll, "premise %d (%s) = %.17g clipped to [%.17g, %.17g] at x = (%.17g, "
                         "%.17g, %.17g, %.17g)", k + 1, PREMISES[k], s[k], lo, hi, x_d, dx_d, phi, dphi);
        w0[k] = (hi - v) / (hi - lo);
        w1[k] = 1.0 - w0[k];
    }
    int n = 0;
    for (int ia = 0; ia < 2; ++ia) {
        const double wa = ia ? w1[0] : w0[0];
        for (int ib = 0; ib < 2; ++ib) {
            const double wab = wa * (ib ? w1[1] : w0[1]);
            for (int ic = 0; ic < 2; ++ic) {
                const double wabc = wab * (ic ? w1[2] : w0[2]);
                h[n++] = wabc * w0[3];
                h[n++] = wabc * w1[3];
            }
        }
    }
}

#if !defined(MODEL_KIND_FUZZY)
/* u (N) of eq. (10) at the inputs (pdc_scalar). */
static double pdc_law(Instance *inst, const double *r)
{
    const double x_d = r[VR_x_d], dx_d = r[VR_dx_d], phi = r[VR_phi], dphi = r[VR_dphi];
    double h[16];
    rule_weights(inst, r, h);
    double u = 0.0;
    for (int i = 0; i < 16; ++i)
        u -= h[i] * (K_AT(r, i, 0) * x_d + K_AT(r, i, 1) * dx_d + K_AT(r, i, 2) * phi + K_AT(r, i, 3) * dphi);
    return u;
}

/* V = x^T Q x (lyapunov_scalar). */
static double lyapunov(const double *r)
{
    const double x[4] = {r[VR_x_d], r[VR_dx_d], r[VR_phi], r[VR_dphi]};
    double v = 0.0;
    for (int i = 0; i < 4; ++i)
        v += x[i] * (Q_AT(r, i, 0) * x[0] + Q_AT(r, i, 1) * x[1] + Q_AT(r, i, 2) * x[2] + Q_AT(r, i, 3) * x[3]);
    return v;
}
#else
/* w0(phi) = (s_max[2] - cos phi)/(s_max[2] - s_min[2]), cos phi clipped (fuzzy_lyapunov.fuzzy_law_scalar); *slope:
 * dw0/dphi = sin(phi)/(s_max[2] - s_min[2]) strictly inside the bounds, 0 where clipped (lyapunov_gradient). */
static double z_weight(const double *r, double *slope)
{
    const double lo = S_MIN(r, 1), hi = S_MAX(r, 1), c = cos(r[VR_phi]);
    double v = c > lo ? c : lo;
    if (v > hi)
        v = hi;
    *slope = (c > lo && c < hi) ? (1.0 / (hi - lo)) * sin(r[VR_phi]) : 0.0;
    return (hi - v) / (hi - lo);
}

/* Z(phi) at the inputs and its Cholesky factor L (Z = L L^T), in fuzzy_lyapunov._solve4's order. */
static void z_factor(const double *r, double *slope, double L[4][4])
{
    const double w0 = z_weight(r, slope);
    double Z[4][4];
    for (int i = 0; i < 4; ++i)
        for (int j = 0; j < 4; ++j) {
            Z[i][j] = w0 * ZA_AT(r, i, j) + (1.0 - w0) * ZB_AT(r, i, j);
            L[i][j] = 0.0;
        }
    for (int i = 0; i < 4; ++i)
        for (int j = 0; j <= i; ++j) {
            double acc = 0.0;
            for (int k = 0; k < j; ++k)
                acc += L[i][k] * L[j][k];
            acc = Z[i][j] - acc;
            L[i][j] = i == j ? sqrt(acc) : acc / L[j][j];
        }
}

/* out = Z^-1 b from the factor L (forward then back substitution, _solve4's order). */
static void z_solve(double L[4][4], const double b[4], double out[4])
{
    double y[4];
    for (int i = 0; i < 4; ++i) {
        double acc = 0.0;
        for (int k = 0; k < i; ++k)
            acc += L[i][k] * y[k];
        y[i] = (b[i] - acc) / L[i][i];
    }
    for (int i = 3; i >= 0; --i) {
        double acc = 0.0;
        for (int k = i + 1; k < 4; ++k)
            acc += L[k][i] * out[k];
        out[i] = (y[i] - acc) / L[i][i];
    }
}

/* u = -sum_j h_j G_j Z(phi)^-1 x (N) and V = x^T Z(phi)^-1 x at the inputs (fuzzy_law_scalar). */
static double pdc_law(Instance *inst, const double *r)
{
    const double x[4] = {r[VR_x_d], r[VR_dx_d], r[VR_phi], r[VR_dphi]};
    double h[16], L[4][4], y[4], slope;
    rule_weights(inst, r, h);
    z_factor(r, &slope, L);
    z_solve(L, x, y);
    double u = 0.0;
    for (int i = 0; i < 16; ++i)
        u -= h[i] * (K_AT(r, i, 0) * y[0] + K_AT(r, i, 1) * y[1] + K_AT(r, i, 2) * y[2] + K_AT(r, i, 3) * y[3]);
    return u;
}

static double lyapunov(const double *r)
{
    const double x[4] = {r[VR_x_d], r[VR_dx_d], r[VR_phi], r[VR_dphi]};
    double L[4][4], y[4], slope;
    z_factor(r, &slope, L);
    z_solve(L, x, y);
    return x[0] * y[0] + x[1] * y[1] + x[2] * y[2] + x[3] * y[3];
}
#endif

/* fmi2OK if every s_min[k] < s_max[k], else fails naming the first pair that is not. */
static fmi2Status check_bounds(Instance *inst)
{
    for (int k = 0; k < 4; ++k) {
        const double lo = S_MIN(inst->r, k), hi = S_MAX(inst->r, k);
        if (!(lo < hi))
            return instance_fail(inst, "premise bounds must satisfy s_min[%d] < s_max[%d], got %.17g and %.17g",
                                 k + 1, k + 1, lo, hi);
    }
    return fmi2OK;
}

fmi2Status model_check_real(Instance *inst, fmi2ValueReference vr, double value)
{
    switch (vr) {
    case VR_phi_max:
        if (!(0.0 < value && value < PI_HALF))
            return instance_fail(inst, "fmi2SetReal: parameter phi_max must be in (0, pi/2) rad so that "
                                 "cos(phi_max) > 0, got %.17g", value);
        return fmi2OK;
    case VR_dphi_max:
        if (!(value > 0.0))
            return instance_fail(inst, "fmi2SetReal: parameter dphi_max must be > 0 rad/s, got %.17g", value);
        return fmi2OK;
    case VR_m0:
    case VR_m1:
        if (!(value > 0.0))
            return instance_fail(inst, "fmi2SetReal: parameter %s must be > 0 kg, got %.17g",
                                 vr == VR_m0 ? "m0" : "m1", value);
        return fmi2OK;
    default:
        return fmi2OK;
    }
}

fmi2Status model_real_changed(Instance *inst, fmi2ValueReference vr)
{
    /* during initialization a pair may be set in two calls: checked on exit; while stepping at once */
    if (vr >= VR_s_min_1 && vr < VR_s_max_1 + 4 && !instance_initializing(inst))
        return check_bounds(inst);
    return fmi2OK;
}

fmi2Status model_update(Instance *inst, fmi2ValueReference vr)
{
    double *r = inst->r;
    if (vr == VR_u && (inst->stale & STALE_U)) {
        if (check_bounds(inst) != fmi2OK)
            return fmi2Error;
        const double u = pdc_law(inst, r);
        if (!isfinite(u))
            return instance_fail(inst, "u is not finite at x = (%.17g, %.17g, %.17g, %.17g)", r[VR_x_d],
                                 r[VR_dx_d], r[VR_phi], r[VR_dphi]);
        r[VR_u] = u;
        instance_log(inst, LOG_logAll, "u = %.17g N at x = (%.17g, %.17g, %.17g, %.17g)", u, r[VR_x_d], r[VR_dx_d],
                     r[VR_phi], r[VR_dphi]);
        inst->stale &= ~STALE_U;
    } else if (vr == VR_V && (inst->stale & STALE_V)) {
#if defined(MODEL_KIND_FUZZY)
        if (check_bounds(inst) != fmi2OK) /* Z(phi) weighs by the s2 bounds */
            return fmi2Error;
#endif
        const double v = lyapunov(r);
        if (!isfinite(v))
            return instance_fail(inst, "V is not finite at x = (%.17g, %.17g, %.17g, %.17g)", r[VR_x_d],
                                 r[VR_dx_d], r[VR_phi], r[VR_dphi]);
        r[VR_V] = v;
        inst->stale &= ~STALE_V;
    } else if (vr == VR_in_box && (inst->stale & STALE_BOX)) {
        const double phi = r[VR_phi], dphi = r[VR_dphi], pm = r[VR_phi_max], dm = r[VR_dphi_max];
        inst->b[VR_in_box - N_REALS] = (-pm <= phi && phi <= pm && -dm <= dphi && dphi <= dm) ? fmi2True
                                                                                              : fmi2False;
        inst->stale &= ~STALE_BOX;
    } else if (vr == VR_in_region && (inst->stale & STALE_REGION)) {
        if (model_update(inst, VR_V) != fmi2OK || model_update(inst, VR_in_box) != fmi2OK)
            return fmi2Error;
        inst->b[VR_in_region - N_REALS] = (inst->b[VR_in_box - N_REALS] && r[VR_V] <= r[VR_c_star]) ? fmi2True
                                                                                                  : fmi2False;
        inst->stale &= ~STALE_REGION;
    }
    return fmi2OK;
}

fmi2Status model_exit_initialization(Instance *inst)
{
    return check_bounds(inst);
}

fmi2Status model_do_step(Instance *inst, double t, double h)
{
    /* no state: the outputs follow the inputs whenever they are read */
    (void)inst;
    (void)t;
    (void)h;
    return fmi2OK;
}

/* d sinc(phi) / d phi, with the series of sinc below 1e-4. */
static double sinc_slope(double phi)
{
    if (fabs(phi) < 1e-4)
        return -phi / 3.0 + phi * phi * phi / 30.0;
    return (phi * cos(phi) - sin(phi)) / (phi * phi);
}

/* The 16 rule weights h and their slopes dh/dphi, dh/ddphi at the inputs (0 where a premise is clipped). */
static void rule_slopes(const double *r, double h[16], double dh_phi[16], double dh_dphi[16])
{
    const double phi = r[VR_phi], dphi = r[VR_dphi], sn = sin(phi), cs = cos(phi);
    const double den = r[VR_m0] + r[VR_m1] * sn * sn;
    const double s[4] = {1.0 / den, cs, sinc(phi), dphi * sn};
    /* ds_k/dphi and ds_k/ddphi */
    const double ds_phi[4] = {-2.0 * r[VR_m1] * sn * cs / (den * den), -sn, sinc_slope(phi), dphi * cs};
    const double ds_dphi[4] = {0.0, 0.0, 0.0, sn};
    double w0[4], w1[4], dw0[4]; /* w_k0, w_k1 and dw_k0/ds_k (dw_k1/ds_k = -dw_k0/ds_k) */
    for (int k = 0; k < 4; ++k) {
        const double lo = S_MIN(r, k), hi = S_MAX(r, k);
        double v = s[k];
        dw0[k] = -1.0 / (hi - lo);
        if (v < lo) {
            v = lo;
            dw0[k] = 0.0;
        } else if (v > hi) {
            v = hi;
            dw0[k] = 0.0;
        }
        w0[k] = (hi - v) / (hi - lo);
        w1[k] = 1.0 - w0[k];
    }
    for (int rule = 0; rule < 16; ++rule) {
        double w[4], dw[4];
        for (int k = 0; k < 4; ++k) {
            const int bit = (rule >> (3 - k)) & 1; /* rule = 8 b1 + 4 b2 + 2 b3 + b4 */
            w[k] = bit ? w1[k] : w0[k];
            dw[k] = bit ? -dw0[k] : dw0[k];
        }
        h[rule] = w[0] * w[1] * w[2] * w[3];
        dh_phi[rule] = dh_dphi[rule] = 0.0;
        for (int k = 0; k < 4; ++k) {
            double others = 1.0;
            for (int m = 0; m < 4; ++m)
                if (m != k)
                    others *= w[m];
            dh_phi[rule] += others * dw[k] * ds_phi[k];
            dh_dphi[rule] += others * dw[k] * ds_dphi[k];
        }
    }
}

#if !defined(MODEL_KIND_FUZZY)
/* du/dx of eq. (10) at the inputs, the memberships' slopes included. */
static void pdc_gradient(const double *r, double grad[4])
{
    const double x[4] = {r[VR_x_d], r[VR_dx_d], r[VR_phi], r[VR_dphi]};
    double h[16], dh_phi[16], dh_dphi[16];
    rule_slopes(r, h, dh_phi, dh_dphi);
    for (int j = 0; j < 4; ++j)
        grad[j] = 0.0;
    for (int rule = 0; rule < 16; ++rule) {
        double kx = 0.0;
        for (int j = 0; j < 4; ++j)
            kx += K_AT(r, rule, j) * x[j];
        for (int j = 0; j < 4; ++j)
            grad[j] -= h[rule] * K_AT(r, rule, j);
        grad[2] -= kx * dh_phi[rule];
        grad[3] -= kx * dh_dphi[rule];
    }
}

/* dV/dx_j = sum_i (Q_ij + Q_ji) x_i */
static void lyapunov_gradient(const double *r, double grad[4])
{
    const double x[4] = {r[VR_x_d], r[VR_dx_d], r[VR_phi], r[VR_dphi]};
    for (int j = 0; j < 4; ++j) {
        double d = 0.0;
        for (int i = 0; i < 4; ++i)
            d += (Q_AT(r, i, j) + Q_AT(r, j, i)) * x[i];
        grad[j] = d;
    }
}
#else
/* y = Z^-1 x, D y with D = Z_a - Z_b, and dw0/dphi at the inputs. */
static double fuzzy_parts(const double *r, double L[4][4], double y[4], double dy[4])
{
    const double x[4] = {r[VR_x_d], r[VR_dx_d], r[VR_phi], r[VR_dphi]};
    double slope;
    z_factor(r, &slope, L);
    z_solve(L, x, y);
    for (int i = 0; i < 4; ++i) {
        dy[i] = 0.0;
        for (int j = 0; j < 4; ++j)
            dy[i] += (ZA_AT(r, i, j) - ZB_AT(r, i, j)) * y[j];
    }
    return slope;
}

/* du/dx of u = -sum_j h_j G_j y, y = Z(phi)^-1 x: dy/dx_k = Z^-1 (e_k - [k = phi] dw0/dphi (Z_a - Z_b) y), so
 * du/dx_k = -sum_j (dh_j/dx_k) G_j y - q_k + [k = phi] dw0/dphi q^T (Z_a - Z_b) y with q = Z^-1 sum_j h_j G_j. */
static void pdc_gradient(const double *r, double grad[4])
{
    double L[4][4], y[4], dy[4], h[16], dh_phi[16], dh_dphi[16], gbar[4] = {0.0, 0.0, 0.0, 0.0}, q[4];
    const double slope = fuzzy_parts(r, L, y, dy);
    rule_slopes(r, h, dh_phi, dh_dphi);
    double du_phi = 0.0, du_dphi = 0.0;
    for (int rule = 0; rule < 16; ++rule) {
        double gy = 0.0;
        for (int j = 0; j < 4; ++j) {
            gy += K_AT(r, rule, j) * y[j];
            gbar[j] += h[rule] * K_AT(r, rule, j);
        }
        du_phi += dh_phi[rule] * gy;
        du_dphi += dh_dphi[rule] * gy;
    }
    z_solve(L, gbar, q); /* Z is symmetric: gbar^T Z^-1 = q^T */
    double qdy = 0.0;
    for (int j = 0; j < 4; ++j) {
        grad[j] = -q[j];
        qdy += q[j] * dy[j];
    }
    grad[2] += slope * qdy - du_phi;
    grad[3] -= du_dphi;
}

/* dV/dx = 2 y - [k = phi] dw0/dphi y^T (Z_a - Z_b) y (fuzzy_lyapunov.lyapunov_gradient) */
static void lyapunov_gradient(const double *r, double grad[4])
{
    double L[4][4], y[4], dy[4];
    const double slope = fuzzy_parts(r, L, y, dy);
    for (int j = 0; j < 4; ++j)
        grad[j] = 2.0 * y[j];
    grad[2] -= slope * (y[0] * dy[0] + y[1] * dy[1] + y[2] * dy[2] + y[3] * dy[3]);
}
#endif

fmi2Status model_partial(Instance *inst, fmi2ValueReference unknown, fmi2ValueReference known, double *value)
{
    const double *r = inst->r;
    int j;
    switch (known) {
    case VR_x_d: j = 0; break;
    case VR_dx_d: j = 1; break;
    case VR_phi: j = 2; break;
    case VR_dphi: j = 3; break;
    default:
        return instance_fail(inst, "fmi2GetDirectionalDerivative: value reference %u is not an input (x_d, dx_d, "
                             "phi, dphi)", (unsigned)known);
    }
    void (*gradient)(const double *, double[4]);
    if (unknown == VR_u)
        gradient = pdc_gradient;
    else if (unknown == VR_V)
        gradient = lyapunov_gradient;
    else
        return instance_fail(inst, "fmi2GetDirectionalDerivative: value reference %u is not an output (u, V)",
                             (unsigned)unknown);
    if (check_bounds(inst) != fmi2OK)
        return fmi2Error;
    double grad[4];
    gradient(r, grad);
    *value = grad[j];
    return fmi2OK;
}
