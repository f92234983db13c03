/* Validation of the plain parameters of the physics blocks: a table of named values that
 * must be finite and >= 0 (or > 0 when strict). Header-only, shared by every block. */
#ifndef PARAM_CHECK_H
#define PARAM_CHECK_H

#include <math.h>
#include <stddef.h>
#include <stdio.h>

typedef struct {
    const char *name;
    double value;
    int strict; /* 1: must be > 0, 0: must be >= 0 */
} NonNegative;

#define PARAM_COUNT(table) (sizeof(table) / sizeof((table)[0]))

/* Name of the first entry that is not finite or is negative (zero when strict), the reason
 * written to why; NULL if all are valid. */
static inline const char *first_negative_parameter(const NonNegative *table, size_t count,
                                                   char *why, size_t n) {
    for (size_t i = 0; i < count; i++) {
        const double v = table[i].value;
        if (!isfinite(v) || v < 0.0 || (table[i].strict && v == 0.0)) {
            snprintf(why, n, "%s = %g must be %s", table[i].name, v,
                     table[i].strict ? "> 0" : ">= 0");
            return table[i].name;
        }
    }
    return NULL;
}

#endif
