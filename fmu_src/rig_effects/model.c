/* RigEffects: CoupledRig (eqs 12-13) plus the opt-in effect library of the sim-to-real gap
 * diagnosis (rig_effects_physics, equations in docs/diagnosis.md), composed from the blocks:
 * structure_physics (eq 14), tmd_physics (tmd_eval for the rigid inerter; its friction law
 * and drivetrain split of eqs 10-11 when the shafts are degrees of freedom of their own).
 * All effects default to off; then the rigid-inerter branch performs CoupledRig's
 * arithmetic operation for operation.
 *
 * Shape parameters (belt ratio exponent and damping, contact restitution, viscous and
 * Stribeck support friction, quadratic spring term, ratio bias) select each effect's law;
 * at their defaults the arithmetic is the simplest law's, operation for operation.
 *
 * States (8): x, v, u = y - x, u', and two optional rotational degrees of freedom in
 * rack-equivalent coordinates (q = d_p * shaft angle, drive-side units):
 *   inerter_*  the pinion + CVT drive shaft, its own DOF when backlash_half_gap > 0;
 *   flywheel_* the driven shaft + flywheel, its own DOF when belt_mode_frequency > 0.
 * A DOF that is not active (or the whole TMD when tmd_attached = false) relaxes to zero
 * with time constant RELAX_TIME, which keeps the period map of steady-state solvers
 * non-singular. The inertance is then lumped on the next body inwards, as in eq 10. */
#include <math.h>
#include <stdio.h>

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

/* Settings of the effect parameters that are valid one by one but not together: the
 * restitution replaces backlash_contact_damping, so both cannot be given; the true ratio
 * must stay > 0 over the set range. */
static const char *effects_invalid_combination(const ModelVariables *v, char *why, size_t n) {
    ModelVariables defaults;
    vars_set_start(&defaults);
    if (v->backlash_restitution > 0.0 &&
        v->backlash_contact_damping != defaults.backlash_contact_damping) {
        snprintf(why, n, "backlash_restitution = %g conflicts with backlash_contact_damping = %g"
                 " (give one: a restitution > 0 sets the contact damping)",
                 v->backlash_restitution, v->backlash_contact_damping);
        return "backlash_restitution";
    }
    const EffectParams ep = EFFECT_PARAMS(v);
    const double r_low = effects_true_ratio(&ep, v->cvt_ratio_min);
    if (!(r_low > 0.0)) {
        snprintf(why, n, "ratio_bias = %g makes the true ratio %g <= 0 at cvt_ratio_min = %g",
                 ep.beta, r_low, v->cvt_ratio_min);
        return "ratio_bias";
    }
    return NULL;
}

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
    bad = effects_invalid_combination(v, why, sizeof why);
    if (bad) return fmu_invalid_parameter(comp, bad, why);
    return fmi2OK;
}

static int dof_effects(const EffectParams *ep) {
    return ep->tmd_attached && (ep->b > 0.0 || ep->omega_b > 0.0);
}

/* The TMD parameters at the true ratio r_set (1 + delta) + beta: with a ratio offset or bias
 * the true ratio may leave the set range, so it is not clamped. */
static TmdParams true_ratio_params(const TmdParams *tp, const EffectParams *ep) {
    TmdParams tpr = *tp;
    if (ep->delta != 0.0 || ep->beta != 0.0) {
        tpr.r_min = 0.0;
        tpr.r_max = INFINITY;
    }
    return tpr;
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
        const TmdParams tpr = true_ratio_params(&p, &ep);
        tmd_ratio_jump(&tpr, effects_true_ratio(&ep, in.previous),
                       effects_true_ratio(&ep, in.applied), v->main_mass, &v->v,
                       &v->relative_velocity);
    }
    return in.status;
}

/* The TMD side at one state: u'' = W0 + W1 a and F = F0 + F1 a (a: main-mass acceleration),
 * the shaft accelerations q1'', q2'' (independent of a), their partials over the six
 * TMD-side states (index: local index - L_U), and which states relax to zero. */
typedef struct {
    double W0, W1, F0, F1;
    double dW0[6], dF0[6], dq1[6], dq2[6];
    double q1dd, q2dd;
    int relax[NS];
} TmdSide;

/* no TMD: eq 14 alone, every TMD-side state relaxes */
static void side_detached(TmdSide *s) {
    for (int i = L_U; i < NS; i++) s->relax[i] = 1;
}

/* rigid inerter: tmd_eval (eqs 12-13) plus the nonlinear spring terms; no shaft DOFs */
static void side_rigid(const TmdParams *tpr, const EffectParams *ep, double r, double u,
                       double w, TmdSide *s) {
    TmdEval te;
    tmd_eval(tpr, r, u, w, &te);
    double dk3;
    const double f3 = spring_nonlinear(ep, u, &dk3);
    const double Dt = tpr->m + te.rt.I;
    s->W0 = te.W0 + (-f3 / Dt);
    s->W1 = te.W1;
    s->F0 = te.F0 + tpr->m * f3 / Dt;
    s->F1 = te.F1;
    s->dW0[0] = te.dW0_du + (-dk3 / Dt);
    s->dW0[1] = te.dW0_dw;
    s->dF0[0] = te.dF0_du + tpr->m * dk3 / Dt;
    s->dF0[1] = te.dF0_dw;
    s->relax[L_Q1] = s->relax[L_P1] = s->relax[L_Q2] = s->relax[L_P2] = 1;
}

/* What the shaft branches share: the drivetrain split (tmd_split_terms), the belt
 * stiffness kb and dashpot kbd, the contact damping cc, and g(u, u') = k u + f_nl(u) + c_u u'
 * + friction, the force of the TMD's own spring, dashpot and dry friction on its mass
 * (eq 13), with its partials. */
typedef struct {
    TmdSplit sp;
    double kb, kbd, cc;
    double g, g_u, g_w;
} ShaftTerms;

static ShaftTerms shaft_terms(const TmdParams *tp, const EffectParams *ep, double r, double u,
                              double w) {
    ShaftTerms st;
    st.sp = tmd_split_terms(tp, r);
    double dk3, friction_w;
    const double f3 = spring_nonlinear(ep, u, &dk3);
    st.g = tp->k * u + f3 + st.sp.c_u * w + tmd_friction(tp, w, &friction_w);
    st.g_u = tp->k + dk3;
    st.g_w = st.sp.c_u + friction_w;
    st.kb = belt_stiffness(ep, st.sp.I_b, r);
    st.kbd = ep->zeta_b > 0.0 ? belt_damping(ep, st.kb, st.sp.I_b) : 0.0;
    /* restitution: the impact of the rack (mass m) on what q1 carries (I_a with an elastic
     * belt, I_a + I_b with a rigid one), effective mass m I_p / (m + I_p) */
    st.cc = ep->c_c;
    if (ep->e_rest > 0.0) {
        const double Ip = ep->omega_b > 0.0 ? st.sp.I_a : st.sp.I_a + st.sp.I_b;
        st.cc = backlash_damping_of_restitution(ep->e_rest, ep->k_c, tp->m * Ip / (tp->m + Ip));
    }
    return st;
}

/* the driven shaft + flywheel on the elastic belt, driven from state `drive` (q1 with
 * backlash, else u; its rate is state drive + 1):
 * q2'' = (k_b (q_drive - q2) + c_bd (q_drive' - q2') - c_b q2') / I_b; returns the belt
 * force k_b (q_drive - q2) + c_bd (q_drive' - q2') */
static double driven_shaft(const ShaftTerms *st, const double *z, int drive, TmdSide *s) {
    const double kb = st->kb, Ib = st->sp.I_b, cb = st->sp.c_b, kbd = st->kbd;
    double Fb = kb * (z[drive] - z[L_Q2]);
    if (kbd != 0.0) Fb += kbd * (z[drive + 1] - z[L_P2]);
    s->q2dd = (Fb - cb * z[L_P2]) / Ib;
    s->dq2[drive - L_U] = kb / Ib;
    s->dq2[L_Q2 - L_U] = -kb / Ib;
    s->dq2[L_P2 - L_U] = -cb / Ib;
    if (kbd != 0.0) {
        s->dq2[drive + 1 - L_U] += kbd / Ib;
        s->dq2[L_P2 - L_U] -= kbd / Ib;
    }
    return Fb;
}

/* backlash: the rack drives the pinion (q1) through the dead-zone contact; the drive shaft
 * carries the driven side too unless the belt is elastic */
static void side_backlash(const TmdParams *tp, const EffectParams *ep, const ShaftTerms *st,
                          const double *z, TmdSide *s) {
    const double u = z[L_U], w = z[L_W];
    const double Ia = st->sp.I_a, Ib = st->sp.I_b, ca = st->sp.c_a, cb = st->sp.c_b;
    double dFs, dFsd;
    const double Fc = backlash_contact(ep, st->cc, u - z[L_Q1], w - z[L_P1], &dFs, &dFsd);
    /* m (a + u'') = -g - Fc;  F = -m (a + u'') = g + Fc */
    s->W1 = -1.0;
    s->W0 = -(st->g + Fc) / tp->m;
    s->F1 = 0.0;
    s->F0 = st->g + Fc;
    const double dFc[6] = {dFs, dFsd, -dFs, -dFsd, 0.0, 0.0};
    for (int j = 0; j < 6; j++) {
        s->dF0[j] = dFc[j];
        s->dW0[j] = -dFc[j] / tp->m;
    }
    s->dF0[0] += st->g_u;
    s->dF0[1] += st->g_w;
    s->dW0[0] -= st->g_u / tp->m;
    s->dW0[1] -= st->g_w / tp->m;
    if (ep->omega_b > 0.0) {
        const double Fb = driven_shaft(st, z, L_Q1, s);
        s->q1dd = (Fc - ca * z[L_P1] - Fb) / Ia;
        for (int j = 0; j < 6; j++) s->dq1[j] = dFc[j] / Ia;
        s->dq1[L_P1 - L_U] -= ca / Ia;
        s->dq1[L_Q1 - L_U] -= st->kb / Ia;
        s->dq1[L_Q2 - L_U] += st->kb / Ia;
        if (st->kbd != 0.0) {
            s->dq1[L_P1 - L_U] -= st->kbd / Ia;
            s->dq1[L_P2 - L_U] += st->kbd / Ia;
        }
    } else {
        s->q1dd = (Fc - (ca + cb) * z[L_P1]) / (Ia + Ib);
        for (int j = 0; j < 6; j++) s->dq1[j] = dFc[j] / (Ia + Ib);
        s->dq1[L_P1 - L_U] -= (ca + cb) / (Ia + Ib);
        s->relax[L_Q2] = s->relax[L_P2] = 1;
    }
}

/* belt only: the drive shaft moves with the rack (inertance I_a on u), the driven shaft
 * on the belt */
static void side_belt(const TmdParams *tp, const ShaftTerms *st, const double *z,
                      TmdSide *s) {
    const double w = z[L_W], kb = st->kb, ca = st->sp.c_a;
    const double Fb = driven_shaft(st, z, L_U, s);
    const double Du = tp->m + st->sp.I_a;
    s->W1 = -tp->m / Du;
    s->W0 = -(st->g + ca * w + Fb) / Du;
    s->F0 = -tp->m * s->W0;
    s->F1 = -tp->m * (1.0 + s->W1);
    s->dW0[0] = -(st->g_u + kb) / Du;
    s->dW0[1] = -(st->g_w + ca) / Du;
    s->dW0[L_Q2 - L_U] = kb / Du;
    if (st->kbd != 0.0) {
        s->dW0[1] -= st->kbd / Du;
        s->dW0[L_P2 - L_U] = st->kbd / Du;
    }
    for (int j = 0; j < 6; j++) s->dF0[j] = -tp->m * s->dW0[j];
    s->relax[L_Q1] = s->relax[L_P1] = 1;
}

static void tmd_side(const TmdParams *tpr, const EffectParams *ep, double r, const double *z,
                     TmdSide *s) {
    const TmdSide none = {0};
    *s = none;
    if (!ep->tmd_attached) {
        side_detached(s);
    } else if (!dof_effects(ep)) {
        side_rigid(tpr, ep, r, z[L_U], z[L_W], s);
    } else {
        const ShaftTerms st = shaft_terms(tpr, ep, r, z[L_U], z[L_W]);
        if (ep->b > 0.0) side_backlash(tpr, ep, &st, z, s);
        else side_belt(tpr, &st, z, s);
    }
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
    const TmdParams tpr = true_ratio_params(&tp, &ep);
    e->r_true = effects_true_ratio(&ep, r_set);
    const TmdRatio rt = tmd_ratio_terms(&tpr, e->r_true);
    e->inertance = rt.I;
    e->damping = rt.c;
    TmdSide s;
    tmd_side(&tpr, &ep, e->r_true, z, &s);
    /* the algebraic loop through the inerter, in closed form as in CoupledRig */
    e->F0 = s.F0;
    e->F1 = s.F1;
    e->D = sp.M - s.F1;
    e->a = (e->se.R + s.F0) / e->D;
    e->F = s.F0 + s.F1 * e->a;
    const double uddot = s.W0 + s.W1 * e->a;
    e->dx[L_X] = z[L_V];
    e->dx[L_V] = e->a;
    e->dx[L_U] = z[L_W];
    e->dx[L_W] = uddot;
    e->dx[L_Q1] = z[L_P1];
    e->dx[L_P1] = s.q1dd;
    e->dx[L_Q2] = z[L_P2];
    e->dx[L_P2] = s.q2dd;
    for (int i = L_U; i < NS; i++)
        if (s.relax[i]) e->dx[i] = -z[i] / RELAX_TIME;
    if (J) {
        double da[NS] = {0};
        da[L_X] = e->se.dR_dx / e->D;
        da[L_V] = e->se.dR_dv / e->D;
        for (int j = 0; j < 6; j++) da[L_U + j] = s.dF0[j] / e->D;
        for (int i = 0; i < NS * NS; i++) J[i] = 0.0;
        J[L_X * NS + L_V] = 1.0;
        J[L_U * NS + L_W] = 1.0;
        J[L_Q1 * NS + L_P1] = 1.0;
        J[L_Q2 * NS + L_P2] = 1.0;
        for (int j = 0; j < NS; j++) {
            J[L_V * NS + j] = da[j];
            J[L_W * NS + j] = s.W1 * da[j];
        }
        for (int j = 0; j < 6; j++) {
            J[L_W * NS + L_U + j] += s.dW0[j];
            J[L_P1 * NS + L_U + j] = s.dq1[j];
            J[L_P2 * NS + L_U + j] = s.dq2[j];
        }
        for (int i = L_U; i < NS; i++) {
            if (!s.relax[i]) continue;
            for (int j = 0; j < NS; j++) J[i * NS + j] = 0.0;
            J[i * NS + i] = -1.0 / RELAX_TIME;
        }
    }
    if (ft) {
        for (int i = 0; i < NS; i++) ft[i] = 0.0;
        ft[L_V] = e->se.dR_dt / e->D;
        ft[L_W] = s.relax[L_W] ? 0.0 : s.W1 * ft[L_V];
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
    /* the sensitivity outputs are sampled quantities, not functions of the current states */
    for (int i = 0; i < N_JAC_ROWS; i++) row[i] = 0.0;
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

const char *model_validate_state(const InstanceState *st, char *why, size_t n) {
    /* no discrete fields: the generic checks of core_state_valid() cover the ranges of every
     * field; the effect parameters also obey the rules that no min/max expresses */
    const EffectParams ep = EFFECT_PARAMS(&st->v);
    const char *bad = effects_invalid_parameter(&ep, why, n);
    return bad ? bad : effects_invalid_combination(&st->v, why, n);
}

int model_speed_is_phase(const ModelInstance *comp) {
    /* eq 14: t enters only through the excitation K A cos(s pi t / 30) without run-up */
    return !(comp->s.v.runup_duration > 0.0);
}

void model_jacobian_dependence(const ModelInstance *comp, unsigned char *depends) {
    /* the effects (contact, belt, support friction, spring nonlinearity) make J depend on
     * every state */
    (void)comp;
    for (int k = 0; k < N_STATES; k++) depends[k] = 1;
}
