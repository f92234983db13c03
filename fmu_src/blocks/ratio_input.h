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

#endif
