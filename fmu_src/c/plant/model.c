/*
 * IpocPlant: the inverted pendulum on a cart, eq. (4) of the paper (physics only; FMI in fmi2_glue.c).
 *
 * State x = [x_d (m), dx_d (m/s), phi (rad), dphi (rad/s)], input u (N, force on the cart), parameters
 * m0, m1 (kg), l (m), g (m/s^2) > 0. Co-Simulation: each communication step h is integrated with
 * n = max(1, ceil(h / h_max * (1 - 1e-12))) classic RK4 sub-steps of h/n, u held. Model Exchange: the
 * der(...) variables are the right-hand side at the current state and input.
 * The operations and their order are those of ipoc_cosim/plant.py (rhs_scalar, rk4_step_scalar, substeps),
 * so the results are bit-identical with the same libm.
 */
#include "fp_strict.h"

#include <math.h>

#include "model.h"

/* MAX_SUBSTEPS, the most sub-steps one communication step may take (beyond: fmi2Error, h_max is far too small
 * for h), comes from config.h, generated from ipoc_cosim/plant.py's MAX_SUBSTEPS (one number for every plant). */
#ifndef MAX_SUBSTEPS
#error "config.h defines no MAX_SUBSTEPS: regenerate the sources with ipoc_cosim.fmu.native"
#endif

enum { STALE_DERIVATIVES = 1u };

/* The state outputs start at the initial-state parameters (they have no start value of their own). */
void model_reset(Instance *inst)
{
    inst->r[VR_x_d] = inst->r[VR_x_d0];
    inst->r[VR_dx_d] = inst->r[VR_dx_d0];
    inst->r[VR_phi] = inst->r[VR_phi0];
    inst->r[VR_dphi] = inst->r[VR_dphi0];
}

/* dx/dt of eq. (4): rhs_scalar of ipoc_cosim/plant.py, the same expressions. */
static void rhs(double m0, double m1, double l, double g, double x_d, double dx_d, double phi, double dphi,
                double u, double out[4])
{
    (void)x_d;
    const double s = sin(phi);
    const double c = cos(phi);
    const double den = m0 + m1 * s * s;
    const double w2 = dphi * dphi;
    const double ddx = (-m1 * g * s * c + m1 * l * w2 * s + u) / den;
    const double ddphi = ((m0 + m1) * g * s - m1 * l * w2 * s * c - u * c) / (l * den);
    out[0] = dx_d;
    out[1] = ddx;
    out[2] = dphi;
    out[3] = ddphi;
}

fmi2Status model_check_real(Instance *inst, fmi2ValueReference vr, double value)
{
    const char *name = NULL, *unit = NULL;
    switch (vr) {
    case VR_m0: name = "m0"; unit = "kg"; break;
    case VR_m1: name = "m1"; unit = "kg"; break;
    case VR_l: name = "l"; unit = "m"; break;
    case VR_g: name = "g"; unit = "m/s^2"; break;
    case VR_h_max: name = "h_max"; unit = "s"; break;
    default: return fmi2OK;
    }
    if (!(value > 0.0))
        return instance_fail(inst, "fmi2SetReal: parameter %s must be > 0 %s, got %.17g", name, unit, value);
    return fmi2OK;
}

fmi2Status model_real_changed(Instance *inst, fmi2ValueReference vr)
{
    /* the outputs show the initial state as soon as it is set */
    switch (vr) {
    case VR_x_d0: inst->r[VR_x_d] = inst->r[VR_x_d0]; break;
    case VR_dx_d0: inst->r[VR_dx_d] = inst->r[VR_dx_d0]; break;
    case VR_phi0: inst->r[VR_phi] = inst->r[VR_phi0]; break;
    case VR_dphi0: inst->r[VR_dphi] = inst->r[VR_dphi0]; break;
    default: break;
    }
    return fmi2OK;
}

fmi2Status model_update(Instance *inst, fmi2ValueReference vr)
{
    if (vr < VR_der_x_d || vr > VR_der_dphi || !(inst->stale & STALE_DERIVATIVES))
        return fmi2OK;
    const double *r = inst->r;
    double dx[4];
    rhs(r[VR_m0], r[VR_m1], r[VR_l], r[VR_g], r[VR_x_d], r[VR_dx_d], r[VR_phi], r[VR_dphi], r[VR_u], dx);
    if (!(isfinite(dx[0]) && isfinite(dx[1]) && isfinite(dx[2]) && isfinite(dx[3])))
        return instance_fail(inst, "the derivatives are not finite at x = (%.17g, %.17g, %.17g, %.17g), u = %.17g",
                             r[VR_x_d], r[VR_dx_d], r[VR_phi], r[VR_dphi], r[VR_u]);
    inst->r[VR_der_x_d] = dx[0];
    inst->r[VR_der_dx_d] = dx[1];
    inst->r[VR_der_phi] = dx[2];
    inst->r[VR_der_dphi] = dx[3];
    inst->stale &= ~STALE_DERIVATIVES;
    return fmi2OK;
}

fmi2Status model_exit_initialization(Instance *inst)
{
    (void)inst;
    return fmi2OK;
}

fmi2Status model_do_step(Instance *inst, double t, double h)
{
    double *r = inst->r;
    const double m0 = r[VR_m0], m1 = r[VR_m1], l = r[VR_l], g = r[VR_g], u = r[VR_u];
    const double q = ceil(h / r[VR_h_max] * (1.0 - 1e-12));
    if (q > (double)MAX_SUBSTEPS)
        return instance_fail(inst, "fmi2DoStep: the step h = %.17g s needs %.17g RK4 sub-steps of at most "
                             "h_max = %.17g s (more than %.0f): use a larger h_max or a smaller step", h, q,
                             r[VR_h_max], (double)MAX_SUBSTEPS);
    const long n = q < 1.0 ? 1 : (long)q;
    /* rk4_step_scalar of ipoc_cosim/plant.py */
    const double dt = h / (double)n;
    const double half = 0.5 * dt;
    const double sixth = dt / 6.0;
    double a = r[VR_x_d], b = r[VR_dx_d], c = r[VR_phi], d = r[VR_dphi];
    double k1[4], k2[4], k3[4], k4[4];
    for (long i = 0; i < n; ++i) {
        rhs(m0, m1, l, g, a, b, c, d, u, k1);
        rhs(m0, m1, l, g, a + half * k1[0], b + half * k1[1], c + half * k1[2], d + half * k1[3], u, k2);
        rhs(m0, m1, l, g, a + half * k2[0], b + half * k2[1], c + half * k2[2], d + half * k2[3], u, k3);
        rhs(m0, m1, l, g, a + dt * k3[0], b + dt * k3[1], c + dt * k3[2], d + dt * k3[3], u, k4);
        a += sixth * (k1[0] + 2.0 * (k2[0] + k3[0]) + k4[0]);
        b += sixth * (k1[1] + 2.0 * (k2[1] + k3[1]) + k4[1]);
        c += sixth * (k1[2] + 2.0 * (k2[2] + k3[2]) + k4[2]);
        d += sixth * (k1[3] + 2.0 * (k2[3] + k3[3]) + k4[3]);
    }
    if (!(isfinite(a) && isfinite(b) && isfinite(c) && isfinite(d)))
        return instance_fail(inst, "fmi2DoStep: the state became non-finite in the step from t = %.17g s "
                             "(h = %.17g s, u = %.17g N)", t, h, u);
    r[VR_x_d] = a;
    r[VR_dx_d] = b;
    r[VR_phi] = c;
    r[VR_dphi] = d;
    instance_log(inst, LOG_logAll, "step from t = %.17g s, h = %.17g s (%ld RK4 sub-steps), u = %.17g N: x = "
                 "(%.17g, %.17g, %.17g, %.17g)", t, h, n, u, a, b, c, d);
    return fmi2OK;
}

/* Index of a state value reference in (x_d, dx_d, phi, dphi), 4 for u, -1 otherwise. */
static int known_index(fmi2ValueReference vr)
{
    switch (vr) {
    case VR_x_d: return 0;
    case VR_dx_d: return 1;
    case VR_phi: return 2;
    case VR_dphi: return 3;
    case VR_u: return 4;
    default: return -1;
    }
}

/* The analytic Jacobian of eq. (4): jac[i][j] = d der(x_i) / d (x_d, dx_d, phi, dphi, u)_j at the current values. */
static void rhs_jacobian(const double *r, double jac[4][5])
{
    const double m0 = r[VR_m0], m1 = r[VR_m1], l = r[VR_l], g = r[VR_g];
    const double phi = r[VR_phi], w = r[VR_dphi], u = r[VR_u];
    const double s = sin(phi), c = cos(phi), w2 = w * w;
    const double den = m0 + m1 * s * s, dden = 2.0 * m1 * s * c;                 /* D and dD/dphi */
    const double n1 = -m1 * g * s * c + m1 * l * w2 * s + u;                      /* der(dx_d) = n1 / D */
    const double n2 = (m0 + m1) * g * s - m1 * l * w2 * s * c - u * c;            /* der(dphi) = n2 / (l D) */
    const double dn1 = -m1 * g * (c * c - s * s) + m1 * l * w2 * c;              /* dn1/dphi */
    const double dn2 = (m0 + m1) * g * c - m1 * l * w2 * (c * c - s * s) + u * s; /* dn2/dphi */
    for (int i = 0; i < 4; ++i)
        for (int j = 0; j < 5; ++j)
            jac[i][j] = 0.0;
    jac[0][1] = 1.0;
    jac[2][3] = 1.0;
    jac[1][2] = (dn1 * den - n1 * dden) / (den * den);
    jac[1][3] = 2.0 * m1 * l * w * s / den;
    jac[1][4] = 1.0 / den;
    jac[3][2] = (dn2 * den - n2 * dden) / (l * den * den);
    jac[3][3] = -2.0 * m1 * l * w * s * c / (l * den);
    jac[3][4] = -c / (l * den);
}

fmi2Status model_partial(Instance *inst, fmi2ValueReference unknown, fmi2ValueReference known, double *value)
{
    const int j = known_index(known);
    if (j < 0)
        return instance_fail(inst, "fmi2GetDirectionalDerivative: value reference %u is not a state or the input "
                             "u (x_d, dx_d, phi, dphi, u)", (unsigned)known);
    if (unknown >= VR_der_x_d && unknown <= VR_der_dphi) {
        double jac[4][5];
        rhs_jacobian(inst->r, jac);
        *value = jac[unknown - VR_der_x_d][j];
        return fmi2OK;
    }
    const int i = known_index(unknown);
    if (i < 0 || i == 4)
        return instance_fail(inst, "fmi2GetDirectionalDerivative: value reference %u is not a derivative or an "
                             "output", (unsigned)unknown);
    *value = i == j ? 1.0 : 0.0; /* the outputs are the states; they do not depend on u within a step */
    return fmi2OK;
}
