/* Mathematical constants shared by the physics blocks (C99 has no M_PI). */
#ifndef CONSTANTS_H
#define CONSTANTS_H

#define PI 3.14159265358979323846
/* 2/pi: scales atan to a regularised sign function of amplitude 1 (dry friction, eq 7) */
#define TWO_OVER_PI (2.0 / PI)

#endif
