/* The FMI 2.0 scalar types and status codes the core and the models are written in.
 * FMI 2.0 builds take them from the standard header fmi2Functions.h, which the importer
 * supplies. FMI 3.0 builds (FMU_FMI3 defined, see buildDescription.xml) need no FMI 2.0
 * header: the same types and status values are defined here (fmi3Status has the same
 * values, fmi3_plumbing.c converts by cast). */
#ifndef FMU_TYPES_H
#define FMU_TYPES_H

#ifdef FMU_FMI3
typedef double fmi2Real;
typedef int fmi2Integer;
typedef int fmi2Boolean;
#define fmi2True 1
#define fmi2False 0
typedef enum { fmi2OK, fmi2Warning, fmi2Discard, fmi2Error, fmi2Fatal, fmi2Pending } fmi2Status;
typedef struct fmi2CallbackFunctions fmi2CallbackFunctions; /* only FMI 2.0 instances use it */
#else
#include "fmi2Functions.h"
#endif

#endif
