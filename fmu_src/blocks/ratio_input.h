/* The CVT ratio as an input: clamping with a warning, and detecting a ratio change at the
 * start of a Co-Simulation step (for the momentum-consistent jump). Shared by every model
 * that carries the TMD; uses InstanceState.memory slots 0 and 1. */
#ifndef RATIO_INPUT_H
#define RATIO_INPUT_H

#include "fmu_common.h"
#include "tmd_physics.h"

typedef struct {
    double applied;   /* commanded ratio clamped to [r_min, r_max] */
    double previous;  /* the ratio the current states belong to */
    int changed;      /* a CS step starts with a ratio different from `previous` */
    fmi2Status status;
} RatioInput;

RatioInput ratio_input(ModelInstance *comp, const TmdParams *p, double commanded,
                       int cosim_step);

/* model_check_inputs() of a model with a rigid inerter: ratio_input() of its cvt_ratio,
 * stored as applied_cvt_ratio, and at a ratio change the momentum-consistent jump
 * (tmd_ratio_jump with base mass M_base on the base velocity *v and relative velocity *w)
 * when momentum_consistent is set. */
fmi2Status ratio_input_apply(ModelInstance *comp, int cosim_step, double M_base, double *v,
                             double *w);

#endif
