#include "ratio_input.h"

#include <math.h>

enum { MEM_RATIO = 0, MEM_WARNED = 1 };

RatioInput ratio_input(ModelInstance *comp, const TmdParams *p, double commanded,
                       int cosim_step) {
    RatioInput in = {tmd_clamp_ratio(p, commanded), comp->s.memory[MEM_RATIO], 0, fmi2OK};
    /* warn once per out-of-range value, not at every step */
    if (in.applied != commanded && commanded != comp->s.memory[MEM_WARNED]) {
        in.status = fmu_warning(comp, "cvt_ratio = %g is outside [%g, %g]: clamped to %g",
                                commanded, p->r_min, p->r_max, in.applied);
        comp->s.memory[MEM_WARNED] = commanded;
    }
    if (isnan(in.previous) || !comp->s.is_cosim) {
        /* first call, or Model Exchange: the ratio acts instantaneously */
        comp->s.memory[MEM_RATIO] = in.applied;
    } else if (cosim_step && in.applied != in.previous) {
        in.changed = 1;
        comp->s.memory[MEM_RATIO] = in.applied;
    }
    return in;
}

fmi2Status ratio_input_apply(ModelInstance *comp, int cosim_step, double M_base, double *v,
                             double *w) {
    ModelVariables *mv = &comp->s.v;
    const TmdParams p = TMD_PARAMS(mv);
    const RatioInput in = ratio_input(comp, &p, mv->cvt_ratio, cosim_step);
    mv->applied_cvt_ratio = in.applied;
    if (in.changed && p.momentum_consistent)
        tmd_ratio_jump(&p, in.previous, in.applied, M_base, v, w);
    return in.status;
}
