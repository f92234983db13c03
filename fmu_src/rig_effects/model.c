/* RigEffects: CoupledRig (eqs 12-13, composed from the unchanged tmd_physics and
 * structure_physics blocks) plus the opt-in effect library of the sim-to-real gap diagnosis
 * (rig_effects_physics, equations in docs/diagnosis.md). All effects default to off; then
 * the nominal branch below performs CoupledRig's arithmetic operation for operation.
 *
 * States (8): x, v, u = y - x, u', and two optional rotational degrees of freedom in
 * rack-equivalent coordinates (q = d_p * shaft angle, drive-side units):
 *   inerter_*  the pinion + CVT drive shaft, its own DOF when backlash_half_gap > 0;
 *   flywheel_* the driven shaft + flywheel, its own DOF when belt_mode_frequency > 0.
 * A DOF that is not active (or the whole TMD when tmd_attached = false) relaxes to zero
 * with time constant RELAX_TIME, which keeps the period map of steady-state solvers
 * non-singular. The inertance is then lumped on the next body inwards, as in eq 10. */
#include <math.h>

#include "constants.h"
#include "fmu_common.h"
#include "ratio_input.h"
#include "rig_effects_physics.h"
#include "structure_physics.h"
#include "tmd_physics.h"

#define RELAX_TIME 1e-3 /* [s] */
#define NS 8
enum { L_X, L_V, L_U, L_W, L_Q1, L_P1, L_Q2, L_P2 };
/* the local state order must be the table order */
typedef char state_order_check[(SX_x == L_X && SX_v == L_V &&
                                 SX_relative_displacement == L_U &&
                                 SX_relative_velocity == L_W &&
                                 SX_inerter_displacement == L_Q1 &&
                                 SX_inerter_velocity == L_P1 &&
                                 SX_flywheel_displacement == L_Q2 &&
                                 SX_flywheel_velocity == L_P2 && N_STATES == NS) ? 1 : -1];

fmi2Status model_validate(ModelInstance *comp) {
    char why[200];
    const ModelVariables *v = &comp->s.v;
    const StructureParams sp = STRUCTURE_PARAMS(v);
    const TmdParams tp = TMD_PARAMS(v);
    const EffectParams ep = EFFECT_PARAMS(v);
    const char *bad = structure_invalid_parameter(&sp, why, sizeof why);
    if (!bad) bad = tmd_invalid_parameter(&tp, why, sizeof why);
    if (!bad) bad = effects_invalid_parameter(&ep, why, sizeof why);
    if (bad) return fmu_invalid_parameter(comp, bad, why);
    if (ep.b > 0.0 && ep.omega_b > 0.0 && !(tp.I_1 > 0.0))
        return fmu_error(comp, "fmi2ExitInitializationMode: invalid parameter inertia_drive"
                         " = %g must be > 0 when backlash and belt_elasticity are both on",
                         tp.I_1);
    if (ep.omega_b > 0.0 && !(tp.I_2 > 0.0))
        return fmu_error(comp, "fmi2ExitInitializationMode: invalid parameter inertia_driven"
                         " = %g must be > 0 when belt_mode_frequency > 0", tp.I_2);
    return fmi2OK;
}

static int dof_effects(const EffectParams *ep) {
    return ep->tmd_attached && (ep->b > 0.0 || ep->omega_b > 0.0);
}

fmi2Status model_check_inputs(ModelInstance *comp, int cosim_step) {
    ModelVariables *v = &comp->s.v;
    const TmdParams p = TMD_PARAMS(v);
    const EffectParams ep = EFFECT_PARAMS(v);
    const RatioInput in = ratio_input(comp, &p, v->cvt_ratio, cosim_step);
    v->applied_cvt_ratio = in.applied;
    /* momentum jump of the rigid inerter (tmd_ratio_jump); with a backlash or belt DOF
     * the shaft velocities are kept instead (documented in docs/diagnosis.md) */
    if (in.changed && p.momentum_consistent && ep.tmd_attached && !dof_effects(&ep)) {
        TmdParams wide = p;
        wide.r_min = 0.0;
        wide.r_max = INFINITY;
        tmd_ratio_jump(ep.delta != 0.0 ? &wide : &p, in.previous * (1.0 + ep.delta),
                       in.applied * (1.0 + ep.delta), v->main_mass, &v->v,
                       &v->relative_velocity);
    }
    return in.status;
}

typedef struct {
    StructureEval se;
    double D, a, F0, F1, F;
    double dx[NS];
    double inertance, damping, r_true;
} RigEval;

/* Everything at state z and applied (clamped) set ratio r_set; J (NS x NS, row-major) and
 * ft = df/dt when not NULL. */
static void rig_eval(const ModelVariables *v, double t, const double *z, double r_set,
                     RigEval *e, double *J, double *ft) {
    const StructureParams sp = STRUCTURE_PARAMS(v);
    const TmdParams tp = TMD_PARAMS(v);
    const EffectParams ep = EFFECT_PARAMS(v);
    /* main structure (eq 14) + support friction */
    structure_eval(&sp, t, z[L_X], z[L_V], &e->se);
    double dfs;
    e->se.R -= support_friction(&ep, z[L_V], &dfs);
    e->se.dR_dv -= dfs;
    /* the TMD side: u'' = W0 + W1 a, F = F0 + F1 a, q'' (independent of a), partials
     * over the six TMD-side states (local index - L_U) */
    double W0 = 0.0, W1 = 0.0, F0 = 0.0, F1 = 0.0;
    double dW0[6] = {0}, dF0[6] = {0}, dq1[6] = {0}, dq2[6] = {0};
    double q1dd = 0.0, q2dd = 0.0;
    int relax[NS] = {0};
    TmdParams tpr = tp;
    if (ep.delta != 0.0) { /* the true ratio may leave the set range: no clamping */
        tpr.r_min = 0.0;
        tpr.r_max = INFINITY;
    }
    e->r_true = r_set * (1.0 + ep.delta);
    const TmdRatio rt = tmd_ratio_terms(&tpr, e->r_true);
    e->inertance = rt.I;
    e->damping = rt.c;
    const double u = z[L_U], w = z[L_W];
    if (!ep.tmd_attached) {
        for (int i = L_U; i < NS; i++) relax[i] = 1;
    } else if (!dof_effects(&ep)) {
        /* nominal: rigid inerter, tmd_eval (eqs 12-13) plus the cubic spring term */
        TmdEval te;
        tmd_eval(&tpr, e->r_true, u, w, &te);
        double dk3;
        const double f3 = cubic_spring(&ep, u, &dk3);
        const double Dt = tp.m + te.rt.I;
        W0 = te.W0 + (-f3 / Dt);
        W1 = te.W1;
        F0 = te.F0 + tp.m * f3 / Dt;
        F1 = te.F1;
        dW0[0] = te.dW0_du + (-dk3 / Dt);
        dW0[1] = te.dW0_dw;
        dF0[0] = te.dF0_du + tp.m * dk3 / Dt;
        dF0[1] = te.dF0_dw;
        relax[L_Q1] = relax[L_P1] = relax[L_Q2] = relax[L_P2] = 1;
    } else {
        const double dp2 = tp.d_p * tp.d_p;
        const double Ia = tp.I_1 / dp2, Ib = e->r_true * e->r_true * tp.I_2 / dp2;
        double cu, ca, cb;
        if (tp.damping_model == 0) {
            cu = tp.c_const;
            ca = tp.c_I * Ia;
            cb = tp.c_I * Ib;
        } else {
            cu = tp.c_m;
            ca = tp.c_1 / dp2;
            cb = e->r_true * e->r_true * tp.c_2 / dp2;
        }
        /* forces on the TMD mass from its own spring, dashpot and friction (eq 13) */
        const double sw = tp.sigma * w;
        double dk3;
        const double gu = tp.k * u + cubic_spring(&ep, u, &dk3) + cu * w +
                          tp.d * TWO_OVER_PI * atan(sw);
        const double gu_u = tp.k + dk3;
        const double gu_w = cu + tp.d * TWO_OVER_PI * tp.sigma / (1.0 + sw * sw);
        const double kb = belt_stiffness(&ep, Ib);
        
        if (ep.b > 0.0) {
            double dFs, dFsd;
            const double Fc = backlash_contact(&ep, u - z[L_Q1], w - z[L_P1], &dFs, &dFsd);
            /* m (a + u'') = -gu - Fc;  F = -m (a + u'') = gu + Fc */
            W1 = -1.0;
            W0 = -(gu + Fc) / tp.m;
            F1 = 0.0;
            F0 = gu + Fc;
            const double dFc[6] = {dFs, dFsd, -dFs, -dFsd, 0.0, 0.0};
            for (int j = 0; j < 6; j++) {
                dF0[j] = dFc[j];
                dW0[j] = -dFc[j] / tp.m;
            }
            dF0[0] += gu_u;
            dF0[1] += gu_w;
            dW0[0] -= gu_u / tp.m;
            dW0[1] -= gu_w / tp.m;
            if (ep.omega_b > 0.0) {
                const double Fb = kb * (z[L_Q1] - z[L_Q2]);
                q1dd = (Fc - ca * z[L_P1] - Fb) / Ia;
                q2dd = (Fb - cb * z[L_P2]) / Ib;
                for (int j = 0; j < 6; j++) dq1[j] = dFc[j] / Ia;
                dq1[L_P1 - L_U] -= ca / Ia;
                dq1[L_Q1 - L_U] -= kb / Ia;
                dq1[L_Q2 - L_U] += kb / Ia;
                dq2[L_Q1 - L_U] = kb / Ib;
                dq2[L_Q2 - L_U] = -kb / Ib;
                dq2[L_P2 - L_U] = -cb / Ib;
            } else {
                q1dd = (Fc - (ca + cb) * z[L_P1]) / (Ia + Ib);
                for (int j = 0; j < 6; j++) dq1[j] = dFc[j] / (Ia + Ib);
                dq1[L_P1 - L_U] -= (ca + cb) / (Ia + Ib);
                relax[L_Q2] = relax[L_P2] = 1;
            }
        } else {
            /* belt only: the drive shaft moves with the rack (inertance Ia on u) */
            const double Fb = kb * (u - z[L_Q2]);
            const double Du = tp.m + Ia;
            W1 = -tp.m / Du;
            W0 = -(gu + ca * w + Fb) / Du;
            F0 = -tp.m * W0;
            F1 = -tp.m * (1.0 + W1);
            dW0[0] = -(gu_u + kb) / Du;
            dW0[1] = -(gu_w + ca) / Du;
            dW0[L_Q2 - L_U] = kb / Du;
            for (int j = 0; j < 6; j++) dF0[j] = -tp.m * dW0[j];
            q2dd = (Fb - cb * z[L_P2]) / Ib;
            dq2[0] = kb / Ib;
            dq2[L_Q2 - L_U] = -kb / Ib;
            dq2[L_P2 - L_U] = -cb / Ib;
            relax[L_Q1] = relax[L_P1] = 1;
        }
    }
    /* the algebraic loop through the inerter, in closed form as in CoupledRig */
    e->F0 = F0;
    e->F1 = F1;
    e->D = sp.M - F1;
    e->a = (e->se.R + F0) / e->D;
    e->F = F0 + F1 * e->a;
    const double uddot = W0 + W1 * e->a;
    e->dx[L_X] = z[L_V];
    e->dx[L_V] = e->a;
    e->dx[L_U] = w;
    e->dx[L_W] = uddot;
    e->dx[L_Q1] = z[L_P1];
    e->dx[L_P1] = q1dd;
    e->dx[L_Q2] = z[L_P2];
    e->dx[L_P2] = q2dd;
    for (int i = L_U; i < NS; i++)
        if (relax[i]) e->dx[i] = -z[i] / RELAX_TIME;
    if (J) {
        double da[NS] = {0};
        da[L_X] = e->se.dR_dx / e->D;
        da[L_V] = e->se.dR_dv / e->D;
        for (int j = 0; j < 6; j++) da[L_U + j] = dF0[j] / e->D;
        for (int i = 0; i < NS * NS; i++) J[i] = 0.0;
        J[L_X * NS + L_V] = 1.0;
        J[L_U * NS + L_W] = 1.0;
        J[L_Q1 * NS + L_P1] = 1.0;
        J[L_Q2 * NS + L_P2] = 1.0;
        for (int j = 0; j < NS; j++) {
            J[L_V * NS + j] = da[j];
            J[L_W * NS + j] = W1 * da[j];
        }
        for (int j = 0; j < 6; j++) {
            J[L_W * NS + L_U + j] += dW0[j];
            J[L_P1 * NS + L_U + j] = dq1[j];
            J[L_P2 * NS + L_U + j] = dq2[j];
        }
        for (int i = L_U; i < NS; i++) {
            if (!relax[i]) continue;
            for (int j = 0; j < NS; j++) J[i * NS + j] = 0.0;
            J[i * NS + i] = -1.0 / RELAX_TIME;
        }
    }
    if (ft) {
        for (int i = 0; i < NS; i++) ft[i] = 0.0;
        ft[L_V] = e->se.dR_dt / e->D;
        ft[L_W] = relax[L_W] ? 0.0 : W1 * ft[L_V];
    }
}

static void states_of(const ModelVariables *v, double *z) {
    z[L_X] = v->x;
    z[L_V] = v->v;
    z[L_U] = v->relative_displacement;
    z[L_W] = v->relative_velocity;
    z[L_Q1] = v->inerter_displacement;
    z[L_P1] = v->inerter_velocity;
    z[L_Q2] = v->flywheel_displacement;
    z[L_P2] = v->flywheel_velocity;
}

void model_rhs(const ModelInstance *comp, double t, const double *x, double *dx, double *J,
               double *ft) {
    RigEval e;
    rig_eval(&comp->s.v, t, x, comp->s.v.applied_cvt_ratio, &e, J, ft);
    for (int i = 0; i < NS; i++) dx[i] = e.dx[i];
}

/* derivative and output rows (layout JROW_*) at states z and raw input cvt_ratio r_in */
static void eval_rows(const ModelInstance *comp, const double *z, double r_in, double *row) {
    const ModelVariables *v = &comp->s.v;
    const TmdParams tp = TMD_PARAMS(v);
    const double r = tmd_clamp_ratio(&tp, r_in);
    RigEval e;
    rig_eval(v, comp->s.time, z, r, &e, NULL, NULL);
    row[JROW_der_x] = e.dx[L_X];
    row[JROW_der_v] = e.dx[L_V];
    row[JROW_der_relative_displacement] = e.dx[L_U];
    row[JROW_der_relative_velocity] = e.dx[L_W];
    row[JROW_der_inerter_displacement] = e.dx[L_Q1];
    row[JROW_der_inerter_velocity] = e.dx[L_P1];
    row[JROW_der_flywheel_displacement] = e.dx[L_Q2];
    row[JROW_der_flywheel_velocity] = e.dx[L_P2];
    row[JROW_x] = z[L_X];
    row[JROW_v] = z[L_V];
    row[JROW_relative_displacement] = z[L_U];
    row[JROW_relative_velocity] = z[L_W];
    row[JROW_inerter_displacement] = z[L_Q1];
    row[JROW_inerter_velocity] = z[L_P1];
    row[JROW_flywheel_displacement] = z[L_Q2];
    row[JROW_flywheel_velocity] = z[L_P2];
    row[JROW_y] = z[L_X] + z[L_U];
    row[JROW_a] = e.a;
    row[JROW_relative_force] = e.F;
    row[JROW_inertance] = e.inertance;
    row[JROW_damping] = e.damping;
    row[JROW_applied_cvt_ratio] = r;
    row[JROW_true_cvt_ratio] = e.r_true;
    row[JROW_excitation_force] = e.se.excitation;
}

void model_update(ModelInstance *comp) {
    ModelVariables *v = &comp->s.v;
    const TmdParams tp = TMD_PARAMS(v);
    v->applied_cvt_ratio = tmd_clamp_ratio(&tp, v->cvt_ratio);
    double z[NS];
    states_of(v, z);
    RigEval e;
    rig_eval(v, comp->s.time, z, v->applied_cvt_ratio, &e, NULL, NULL);
    v->der_x = e.dx[L_X];
    v->der_v = v->a = e.a;
    v->der_relative_displacement = e.dx[L_U];
    v->der_relative_velocity = e.dx[L_W];
    v->der_inerter_displacement = e.dx[L_Q1];
    v->der_inerter_velocity = e.dx[L_P1];
    v->der_flywheel_displacement = e.dx[L_Q2];
    v->der_flywheel_velocity = e.dx[L_P2];
    v->y = v->x + v->relative_displacement;
    v->relative_force = e.F;
    v->inertance = e.inertance;
    v->damping = e.damping;
    v->true_cvt_ratio = e.r_true;
    v->excitation_force = e.se.excitation;
}

/* Full Jacobian by central differences of eval_rows (the contact and friction laws are
 * smooth on scales far above the steps); the solver uses the analytic state Jacobian of
 * rig_eval instead. */
void model_jacobian(const ModelInstance *comp, double *J) {
    const ModelVariables *v = &comp->s.v;
    double z[NS], plus[N_JAC_ROWS], minus[N_JAC_ROWS];
    states_of(v, z);
    for (int c = 0; c < N_JAC_COLS; c++) {
        double zp[NS], zm[NS], rp = v->cvt_ratio, rm = v->cvt_ratio, h;
        for (int i = 0; i < NS; i++) zp[i] = zm[i] = z[i];
        if (c < NS) {
            h = 1e-7 * (1e-3 + fabs(z[c]));
            zp[c] += h;
            zm[c] -= h;
        } else {
            h = 1e-7 * (1.0 + fabs(v->cvt_ratio));
            rp += h;
            rm -= h;
        }
        eval_rows(comp, zp, rp, plus);
        eval_rows(comp, zm, rm, minus);
        for (int r = 0; r < N_JAC_ROWS; r++)
            J[r * N_JAC_COLS + c] = (plus[r] - minus[r]) / (2.0 * h);
    }
}
