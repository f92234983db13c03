/* CVTController: the sampled part of the controller (frequency estimate, table, hysteresis,
 * rate limit), on the variables of model_vars.h. No global state: everything lives in
 * ModelVariables, so fmi2Get/SetFMUstate and serialization carry it. */
#ifndef CONTROLLER_LOGIC_H
#define CONTROLLER_LOGIC_H

#include <stddef.h>

#include "model_vars.h"

#define CTL_MAX_PERIODS LEN_ctl_period
#define CTL_MAX_TABLE LEN_ratio_table_speed

/* Name and reason of the first invalid parameter (written to why), or NULL. */
const char *ctl_invalid_parameter(const ModelVariables *v, char *why, size_t n);
/* Ratio of the speed -> ratio table at speed s [rpm] (linear, constant outside). */
double ctl_table_ratio(const ModelVariables *v, double s);
/* Median of n values (n <= CTL_MAX_PERIODS). */
double ctl_median(const double *x, int n);
/* Initial discrete state (before the first sample). */
void ctl_start(ModelVariables *v);
/* Process one sample y [m] of the band-passed displacement and w [m/s] of the TMD relative
 * velocity at time t [s]; update the command (cvt_ratio), target, speed estimate, lock. */
void ctl_sample(ModelVariables *v, double t, double y, double w);

#endif
