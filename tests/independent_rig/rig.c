/*
 * Independent rig emulator: equations of motion in absolute coordinates with explicit shaft
 * coordinates, an L-stable linearly implicit integrator (ROS2, analytic Jacobian) and a Newton
 * shooting solver for the forced periodic steady state.
 *
 * Generalised coordinates (each present only when the configuration needs it):
 *   x   main mass, absolute [m]
 *   xf  frame (outer structure), absolute [m]           (frame-mode variant)
 *   y   TMD mass, absolute [m]                           (config tmd)
 *   p   pinion pitch coordinate rho*phi1, relative [m]   (backlash: own DOF, else p = y - x)
 *   ph2 driven shaft angle [rad]                         (belt elasticity: own DOF, else r*p/rho)
 *
 * Every force element acts along a connection vector g (relative coordinate s = g.q) with a
 * force law f(s, s', t); its generalised force is -g f, so the stiffness/damping Jacobian is
 * g g^T df/ds and g g^T df/ds'. The mass matrix is constant for a run and inverted once.
 *
 * Parameters arrive as one double array; indices are the enum below (mirrored in Python).
 */
#include <math.h>
#include <string.h>

#define RIG_PI 3.14159265358979323846

enum {
    P_M, P_K, P_C, P_A, P_MT, P_KT, P_CRACK, P_C1, P_C2, P_D, P_RHO, P_I1, P_I2, P_R,
    P_HAS_TMD, P_FRIC_SCALE,
    P_BL_MODE, P_BL_HALF, P_BL_K, P_BL_C, P_BL_EPS,
    P_BELT_ON, P_BELT_K, P_BELT_C,
    P_SF_MODE, P_SF_FC, P_SF_CV, P_SF_FS, P_SF_VS, P_SF_VEPS,
    P_K2, P_K3,
    P_KMAIN, P_FRAME_ON, P_MF, P_KF, P_CF, P_CRANK_L,
    P_COUNT
};

#define MAXD 5
#define MAXZ (2 * MAXD)
#define MAXN (MAXZ + 1)
#define MAXE 16

enum { F_LIN, F_CUBIC, F_DRY, F_SUPPORT, F_CONTACT };

typedef struct {
    double g[MAXD];
    int law;
    double a, b, c; /* law coefficients */
} element;

typedef struct {
    const double *p;
    double omega;
    int nd, nz, n;
    int ix, ixf, iy, ip, ib;
    double minv[MAXD][MAXD];
    element el[MAXE];
    int ne;
    double gexc[MAXD]; /* direction of the excitation spring force K e(t) */
    double scale[MAXZ];
} model;

static double sgn_atan(double v, double veps, double *dv)
{
    const double k = 2.0 / RIG_PI;
    double z = v / veps;
    *dv = k / (veps * (1.0 + z * z));
    return k * atan(z);
}

/* softplus ln(1+e^z) and its derivative, the logistic function */
static void softplus(double z, double *sp, double *sig)
{
    if (z > 30.0) {
        *sp = z;
        *sig = 1.0;
    } else if (z < -30.0) {
        *sp = exp(z);
        *sig = exp(z);
    } else {
        *sp = log1p(exp(z));
        *sig = 1.0 / (1.0 + exp(-z));
    }
}

/* force law: returns f, df/ds, df/ds' */
static double law_eval(const model *md, const element *e, double s, double sd, double *fs, double *fv)
{
    const double *p = md->p;
    double f = 0.0;
    *fs = 0.0;
    *fv = 0.0;
    switch (e->law) {
    case F_LIN: /* a s + b s' */
        *fs = e->a;
        *fv = e->b;
        f = e->a * s + e->b * sd;
        break;
    case F_CUBIC: /* a s + b s^2 + c s^3 */
        f = s * (e->a + s * (e->b + s * e->c));
        *fs = e->a + s * (2.0 * e->b + 3.0 * s * e->c);
        break;
    case F_DRY: { /* a s' + b (2/pi) atan(c s') */
        double d;
        double g = sgn_atan(sd, 1.0 / e->c, &d);
        f = e->a * sd + e->b * g;
        *fv = e->a + e->b * d;
        break;
    }
    case F_SUPPORT: { /* guide friction on the main mass */
        int mode = (int)p[P_SF_MODE];
        double fc = p[P_SF_FC], d;
        double sg = sgn_atan(sd, p[P_SF_VEPS], &d);
        double level = fc, dlevel = 0.0;
        if (mode == 3) {
            double vs = p[P_SF_VS];
            double q = sd / vs;
            double ex = exp(-q * q);
            level = fc + (p[P_SF_FS] - fc) * ex;
            dlevel = (p[P_SF_FS] - fc) * ex * (-2.0 * q / vs);
        }
        f = level * sg;
        *fv = level * d + dlevel * sg;
        if (mode == 2) {
            f += p[P_SF_CV] * sd;
            *fv += p[P_SF_CV];
        }
        break;
    }
    case F_CONTACT: {
        int mode = (int)p[P_BL_MODE];
        double h = p[P_BL_HALF], kc = p[P_BL_K], cc = p[P_BL_C];
        double sg = s >= 0.0 ? 1.0 : -1.0;
        double pen = fabs(s) - h, pend = sg * sd;
        if (mode == 2) { /* smooth dead zone: softplus penetration on both sides, odd in s */
            double eps = p[P_BL_EPS];
            double spa, siga, spb, sigb;
            softplus((s - h) / eps, &spa, &siga);
            softplus((-s - h) / eps, &spb, &sigb);
            f = kc * eps * (spa - spb) + cc * sd * (siga + sigb);
            *fs = kc * (siga + sigb) + cc * sd * (siga * (1.0 - siga) - sigb * (1.0 - sigb)) / eps;
            *fv = cc * (siga + sigb);
        } else if (pen > 0.0) {
            double fn, dfn_pen, dfn_pend;
            if (mode == 3) { /* Hertz-type hard stop, Hunt-Crossley damping */
                double sq = sqrt(pen);
                double base = kc * pen * sq;
                fn = base * (1.0 + cc * pend);
                dfn_pen = 1.5 * kc * sq * (1.0 + cc * pend);
                dfn_pend = base * cc;
            } else { /* linear Kelvin-Voigt impact (restitution through cc) */
                fn = kc * pen + cc * pend;
                dfn_pen = kc;
                dfn_pend = cc;
            }
            if (fn > 0.0) {
                f = sg * fn;
                *fs = dfn_pen;          /* d(sg*fn)/ds = sg*dfn/dpen*sg */
                *fv = dfn_pend;         /* sg*dfn/dpend*sg */
            }
        }
        break;
    }
    default:
        break;
    }
    return f;
}

static double excitation(const model *md, double t, double *de)
{
    const double *p = md->p;
    double A = p[P_A], L = p[P_CRANK_L], w = md->omega;
    double th = w * t, s = sin(th), c = cos(th);
    if (L > 0.0) {
        double rt = sqrt(L * L - A * A * s * s);
        *de = w * (-A * s - A * A * s * c / rt);
        return A * c + rt - L;
    }
    *de = -A * w * s;
    return A * c;
}

static int invert(int n, double a[MAXD][MAXD], double inv[MAXD][MAXD])
{
    double m[MAXD][2 * MAXD];
    for (int i = 0; i < n; i++)
        for (int j = 0; j < 2 * n; j++)
            m[i][j] = j < n ? a[i][j] : (j - n == i ? 1.0 : 0.0);
    for (int c = 0; c < n; c++) {
        int piv = c;
        for (int r = c + 1; r < n; r++)
            if (fabs(m[r][c]) > fabs(m[piv][c]))
                piv = r;
        if (fabs(m[piv][c]) < 1e-300)
            return -1;
        if (piv != c)
            for (int j = 0; j < 2 * n; j++) {
                double t = m[c][j];
                m[c][j] = m[piv][j];
                m[piv][j] = t;
            }
        double d = m[c][c];
        for (int j = 0; j < 2 * n; j++)
            m[c][j] /= d;
        for (int r = 0; r < n; r++)
            if (r != c) {
                double f = m[r][c];
                for (int j = 0; j < 2 * n; j++)
                    m[r][j] -= f * m[c][j];
            }
    }
    for (int i = 0; i < n; i++)
        for (int j = 0; j < n; j++)
            inv[i][j] = m[i][n + j];
    return 0;
}

static element *add_el(model *md, int law, double a, double b, double c)
{
    element *e = &md->el[md->ne++];
    memset(e->g, 0, sizeof e->g);
    e->law = law;
    e->a = a;
    e->b = b;
    e->c = c;
    return e;
}

static int setup(model *md, const double *p, double omega)
{
    memset(md, 0, sizeof *md);
    md->p = p;
    md->omega = omega;
    int tmd = p[P_HAS_TMD] > 0.5;
    int frame = p[P_FRAME_ON] > 0.5;
    int bl = tmd && p[P_BL_MODE] > 0.5;
    int belt = tmd && p[P_BELT_ON] > 0.5;
    int n = 0;
    md->ix = n++;
    md->ixf = frame ? n++ : -1;
    md->iy = tmd ? n++ : -1;
    md->ip = bl ? n++ : -1;
    md->ib = belt ? n++ : -1;
    md->nd = n;
    md->nz = 2 * n;
    md->n = 2 * n + 1;
    if (!(omega > 0.0) || !(p[P_M] > 0.0))
        return -1;

    double mm[MAXD][MAXD];
    memset(mm, 0, sizeof mm);
    mm[md->ix][md->ix] = p[P_M];
    if (frame)
        mm[md->ixf][md->ixf] = p[P_MF];

    /* main suspension: 6 springs (scaled), excitation spring, damper, guide friction */
    double gm[MAXD] = {0};
    gm[md->ix] = 1.0;
    if (frame)
        gm[md->ixf] = -1.0;
    element *e = add_el(md, F_LIN, 6.0 * p[P_K] * p[P_KMAIN] + p[P_K], p[P_C], 0.0);
    memcpy(e->g, gm, sizeof gm);
    memcpy(md->gexc, gm, sizeof gm);
    if (p[P_SF_MODE] > 0.5) {
        e = add_el(md, F_SUPPORT, 0.0, 0.0, 0.0);
        memcpy(e->g, gm, sizeof gm);
    }
    if (frame) {
        e = add_el(md, F_LIN, p[P_KF], p[P_CF], 0.0);
        e->g[md->ixf] = 1.0;
    }
    if (tmd) {
        double rho = p[P_RHO], r = p[P_R];
        double gu[MAXD] = {0};
        gu[md->iy] = 1.0;
        gu[md->ix] = -1.0;
        mm[md->iy][md->iy] += p[P_MT];
        e = add_el(md, F_CUBIC, p[P_KT], p[P_K2], p[P_K3]);
        memcpy(e->g, gu, sizeof gu);
        e = add_el(md, F_DRY, p[P_CRACK], p[P_D], p[P_FRIC_SCALE]);
        memcpy(e->g, gu, sizeof gu);
        /* pinion coordinate direction */
        double gp[MAXD] = {0};
        if (bl)
            gp[md->ip] = 1.0;
        else
            memcpy(gp, gu, sizeof gu);
        double jp = p[P_I1] / (rho * rho);
        if (!belt)
            jp += r * r * p[P_I2] / (rho * rho);
        for (int i = 0; i < n; i++)
            for (int j = 0; j < n; j++)
                mm[i][j] += jp * gp[i] * gp[j];
        /* drive shaft damping on phi1 = p/rho */
        e = add_el(md, F_LIN, 0.0, p[P_C1], 0.0);
        for (int i = 0; i < n; i++)
            e->g[i] = gp[i] / rho;
        if (belt) {
            mm[md->ib][md->ib] += p[P_I2];
            e = add_el(md, F_LIN, 0.0, p[P_C2], 0.0);
            e->g[md->ib] = 1.0;
            e = add_el(md, F_LIN, p[P_BELT_K], p[P_BELT_C], 0.0);
            for (int i = 0; i < n; i++)
                e->g[i] = r * gp[i] / rho;
            e->g[md->ib] -= 1.0;
        } else {
            e = add_el(md, F_LIN, 0.0, p[P_C2], 0.0);
            for (int i = 0; i < n; i++)
                e->g[i] = r * gp[i] / rho;
        }
        if (bl) {
            e = add_el(md, F_CONTACT, 0.0, 0.0, 0.0);
            memcpy(e->g, gu, sizeof gu);
            e->g[md->ip] -= 1.0;
        }
    }
    if (invert(n, mm, md->minv) != 0)
        return -1;
    /* state scales for error control and Newton */
    for (int i = 0; i < n; i++) {
        double s = (i == md->ib) ? 1.0 : 0.01;
        md->scale[i] = s;
        md->scale[n + i] = s * omega;
    }
    return 0;
}

/* right-hand side of the augmented autonomous system y = (q, v, t); optional Jacobian */
static void rhs(const model *md, const double *y, double *f, double jac[MAXN][MAXN])
{
    int n = md->nd, N = md->n;
    const double *q = y, *v = y + n;
    double t = y[2 * n];
    double Q[MAXD] = {0}, dQq[MAXD][MAXD], dQv[MAXD][MAXD], dQt[MAXD] = {0};
    if (jac) {
        memset(dQq, 0, sizeof dQq);
        memset(dQv, 0, sizeof dQv);
    }
    for (int k = 0; k < md->ne; k++) {
        const element *e = &md->el[k];
        double s = 0.0, sd = 0.0, fs, fv;
        for (int i = 0; i < n; i++) {
            s += e->g[i] * q[i];
            sd += e->g[i] * v[i];
        }
        double fe = law_eval(md, e, s, sd, &fs, &fv);
        for (int i = 0; i < n; i++) {
            if (e->g[i] == 0.0)
                continue;
            Q[i] -= e->g[i] * fe;
            if (jac)
                for (int j = 0; j < n; j++) {
                    dQq[i][j] -= e->g[i] * e->g[j] * fs;
                    dQv[i][j] -= e->g[i] * e->g[j] * fv;
                }
        }
    }
    double de;
    double ex = excitation(md, t, &de);
    for (int i = 0; i < n; i++) {
        Q[i] += md->gexc[i] * md->p[P_K] * ex;
        dQt[i] = md->gexc[i] * md->p[P_K] * de;
    }
    for (int i = 0; i < n; i++) {
        f[i] = v[i];
        double a = 0.0;
        for (int j = 0; j < n; j++)
            a += md->minv[i][j] * Q[j];
        f[n + i] = a;
    }
    f[2 * n] = 1.0;
    if (!jac)
        return;
    for (int i = 0; i < N; i++)
        for (int j = 0; j < N; j++)
            jac[i][j] = 0.0;
    for (int i = 0; i < n; i++) {
        jac[i][n + i] = 1.0;
        for (int j = 0; j < n; j++) {
            double aq = 0.0, av = 0.0;
            for (int k = 0; k < n; k++) {
                aq += md->minv[i][k] * dQq[k][j];
                av += md->minv[i][k] * dQv[k][j];
            }
            jac[n + i][j] = aq;
            jac[n + i][n + j] = av;
        }
        double at = 0.0;
        for (int k = 0; k < n; k++)
            at += md->minv[i][k] * dQt[k];
        jac[n + i][2 * n] = at;
    }
}

static int lu(int n, double a[MAXN][MAXN], int *piv)
{
    for (int c = 0; c < n; c++) {
        int pr = c;
        for (int r = c + 1; r < n; r++)
            if (fabs(a[r][c]) > fabs(a[pr][c]))
                pr = r;
        piv[c] = pr;
        if (fabs(a[pr][c]) < 1e-300)
            return -1;
        if (pr != c)
            for (int j = 0; j < n; j++) {
                double t = a[c][j];
                a[c][j] = a[pr][j];
                a[pr][j] = t;
            }
        for (int r = c + 1; r < n; r++) {
            double f = a[r][c] / a[c][c];
            a[r][c] = f;
            for (int j = c + 1; j < n; j++)
                a[r][j] -= f * a[c][j];
        }
    }
    return 0;
}

static void lu_solve(int n, double a[MAXN][MAXN], const int *piv, double *b)
{
    for (int c = 0; c < n; c++) {
        if (piv[c] != c) {
            double t = b[c];
            b[c] = b[piv[c]];
            b[piv[c]] = t;
        }
        for (int r = c + 1; r < n; r++)
            b[r] -= a[r][c] * b[c];
    }
    for (int r = n - 1; r >= 0; r--) {
        double s = b[r];
        for (int j = r + 1; j < n; j++)
            s -= a[r][j] * b[j];
        b[r] = s / a[r][r];
    }
}

/* extremes of a cubic Hermite interpolant of (position, velocity) over one step */
static void hermite_ext(double x0, double v0, double x1, double v1, double h, double *mn, double *mx)
{
    if (x0 < *mn) *mn = x0;
    if (x0 > *mx) *mx = x0;
    if (x1 < *mn) *mn = x1;
    if (x1 > *mx) *mx = x1;
    if (v0 * v1 > 0.0)
        return;
    double a = 6.0 * x0 + 3.0 * h * v0 - 6.0 * x1 + 3.0 * h * v1;
    double b = -6.0 * x0 - 4.0 * h * v0 + 6.0 * x1 - 2.0 * h * v1;
    double c = h * v0;
    double roots[2];
    int nr = 0;
    if (fabs(a) < 1e-14 * (fabs(b) + fabs(c) + 1e-300)) {
        if (b != 0.0)
            roots[nr++] = -c / b;
    } else {
        double disc = b * b - 4.0 * a * c;
        if (disc >= 0.0) {
            double sq = sqrt(disc);
            double qq = -0.5 * (b + (b >= 0.0 ? sq : -sq));
            if (qq != 0.0) {
                roots[nr++] = qq / a;
                roots[nr++] = c / qq;
            } else {
                roots[nr++] = 0.0;
            }
        }
    }
    for (int i = 0; i < nr; i++) {
        double s = roots[i];
        if (!(s > 0.0 && s < 1.0))
            continue;
        double s2 = s * s, s3 = s2 * s;
        double xv = (2 * s3 - 3 * s2 + 1) * x0 + (s3 - 2 * s2 + s) * h * v0 + (-2 * s3 + 3 * s2) * x1 +
                    (s3 - s2) * h * v1;
        if (xv < *mn) *mn = xv;
        if (xv > *mx) *mx = xv;
    }
}

typedef struct {
    double rtol;
    long steps, rejects, fevals;
    double h; /* last step size, reused */
} integ;

/*
 * Integrate one forcing period from t=0; z in/out (nz); ext = xmin,xmax,umin,umax (optional).
 * sens (optional, nz*nz row-major, in/out): the sensitivity dz(T)/dz(0), propagated with the
 * same Rosenbrock stages applied to S' = J S on every accepted step (identity on entry).
 */
static int period(const model *md, integ *it, double *z, double *ext, double *sens)
{
    int N = md->n, nz = md->nz;
    const double gam = 1.0 + 1.0 / sqrt(2.0);
    double T = 2.0 * RIG_PI / md->omega;
    double hmax = T / 40.0, hmin = T * 1e-12;
    double y[MAXN], f0[MAXN], k1[MAXN], k2[MAXN], yt[MAXN], ft[MAXN];
    double jac[MAXN][MAXN], jac1[MAXN][MAXN], w[MAXN][MAXN];
    int piv[MAXN];
    double S[MAXN][MAXZ];
    if (sens) {
        for (int i = 0; i < N; i++)
            for (int j = 0; j < nz; j++)
                S[i][j] = (i == j) ? 1.0 : 0.0;
    }
    memcpy(y, z, sizeof(double) * nz);
    y[nz] = 0.0;
    double h = it->h > 0.0 ? it->h : T / 400.0;
    if (h > hmax) h = hmax;
    int ix = md->ix, iy = md->iy, nd = md->nd;
    if (ext) {
        ext[0] = ext[2] = 1e300;
        ext[1] = ext[3] = -1e300;
    }
    double t = 0.0;
    int last = 0;
    while (!last) {
        if (t + h >= T * (1.0 - 1e-12)) {
            h = T - t;
            last = 1;
        }
        rhs(md, y, f0, jac);
        it->fevals++;
        for (;;) {
            for (int i = 0; i < N; i++)
                for (int j = 0; j < N; j++)
                    w[i][j] = (i == j ? 1.0 : 0.0) - gam * h * jac[i][j];
            if (lu(N, w, piv) != 0)
                return -2;
            memcpy(k1, f0, sizeof(double) * N);
            lu_solve(N, w, piv, k1);
            for (int i = 0; i < N; i++)
                yt[i] = y[i] + h * k1[i];
            rhs(md, yt, ft, sens ? jac1 : NULL);
            it->fevals++;
            for (int i = 0; i < N; i++)
                k2[i] = ft[i] - 2.0 * k1[i];
            lu_solve(N, w, piv, k2);
            double err = 0.0;
            for (int i = 0; i < nz; i++) {
                double e = 0.5 * h * (k1[i] + k2[i]);
                double yn = y[i] + h * (1.5 * k1[i] + 0.5 * k2[i]);
                double sc = it->rtol * (md->scale[i] + fmax(fabs(y[i]), fabs(yn)));
                double r = e / sc;
                err += r * r;
            }
            err = sqrt(err / nz);
            if (!isfinite(err))
                err = 1e10;
            if (err <= 1.0) {
                double yn[MAXN];
                for (int i = 0; i < N; i++)
                    yn[i] = y[i] + h * (1.5 * k1[i] + 0.5 * k2[i]);
                if (ext) {
                    hermite_ext(y[ix], y[nd + ix], yn[ix], yn[nd + ix], h, &ext[0], &ext[1]);
                    if (iy >= 0)
                        hermite_ext(y[iy] - y[ix], y[nd + iy] - y[nd + ix], yn[iy] - yn[ix],
                                    yn[nd + iy] - yn[nd + ix], h, &ext[2], &ext[3]);
                }
                if (sens)
                    for (int j = 0; j < nz; j++) {
                        double c1[MAXN], c2[MAXN], st[MAXN];
                        for (int i = 0; i < N; i++) {
                            double a = 0.0;
                            for (int k = 0; k < N; k++)
                                a += jac[i][k] * S[k][j];
                            c1[i] = a;
                        }
                        lu_solve(N, w, piv, c1);
                        for (int i = 0; i < N; i++)
                            st[i] = S[i][j] + h * c1[i];
                        for (int i = 0; i < N; i++) {
                            double a = 0.0;
                            for (int k = 0; k < N; k++)
                                a += jac1[i][k] * st[k];
                            c2[i] = a - 2.0 * c1[i];
                        }
                        lu_solve(N, w, piv, c2);
                        for (int i = 0; i < N; i++)
                            S[i][j] += h * (1.5 * c1[i] + 0.5 * c2[i]);
                    }
                memcpy(y, yn, sizeof(double) * N);
                t += h;
                it->steps++;
                double fac = 0.85 * pow(err > 1e-10 ? err : 1e-10, -0.5);
                if (fac > 4.0) fac = 4.0;
                if (fac < 0.2) fac = 0.2;
                if (!last) {
                    h *= fac;
                    if (h > hmax) h = hmax;
                } else {
                    double hn = h * fac;
                    it->h = hn > hmax ? hmax : hn;
                }
                break;
            }
            it->rejects++;
            last = 0;
            double fac = 0.85 * pow(err, -0.5);
            if (fac < 0.1) fac = 0.1;
            h *= fac;
            if (h < hmin)
                return -3;
        }
        if (it->steps > 50000000L)
            return -4;
    }
    memcpy(z, y, sizeof(double) * nz);
    if (sens)
        for (int i = 0; i < nz; i++)
            for (int j = 0; j < nz; j++)
                sens[i * nz + j] = S[i][j];
    return 0;
}

int rig_ndof(const double *par)
{
    model md;
    setup(&md, par, 1.0);
    return md.nd;
}

int rig_param_count(void) { return P_COUNT; }

/* time-march nper periods; ext over the last period; stats = steps, rejects */
int rig_march(const double *par, double omega, double rtol, int nper, double *z, double *ext,
              double *change, double *stats)
{
    model md;
    if (setup(&md, par, omega) != 0)
        return -1;
    integ it = {rtol, 0, 0, 0, 0.0};
    int nz = md.nz;
    double prev[MAXZ];
    for (int k = 0; k < nper; k++) {
        memcpy(prev, z, sizeof(double) * nz);
        int rc = period(&md, &it, z, k == nper - 1 ? ext : NULL, NULL);
        if (rc != 0)
            return rc;
        double c = 0.0;
        for (int i = 0; i < nz; i++) {
            double r = fabs(z[i] - prev[i]) / md.scale[i];
            if (r > c) c = r;
        }
        if (change)
            *change = c;
    }
    if (stats) {
        stats[0] = (double)it.steps;
        stats[1] = (double)it.rejects;
    }
    return 0;
}

/*
 * Newton shooting for z = Phi(z) (Phi: one forcing period). Monodromy by finite differences.
 * On return: z the periodic state, ext its extremes, mono (nz*nz, row-major) the monodromy
 * matrix at the solution, info = {iterations, residual, steps}. Returns 0 when converged.
 */
int rig_shoot(const double *par, double omega, double rtol, double tol, int maxit, double *z,
              double *ext, double *mono, double *info)
{
    model md;
    if (setup(&md, par, omega) != 0)
        return -1;
    integ it = {rtol, 0, 0, 0, 0.0};
    int nz = md.nz;
    double phi[MAXZ], res[MAXZ], jm[MAXN][MAXN];
    int piv[MAXN];
    /*
     * Newton-Broyden: the Jacobian B = M - I comes from the propagated monodromy M at the first
     * iterate (and again whenever the residual grows); between these, rank-one Broyden updates
     * correct it with the observed residual changes, which also absorbs the part of the
     * sensitivity the step sequence resolves poorly (dry-friction reversals).
     */
    double resn = 1e300, res_acc = 1e300, lam = 1.0;
    double z_acc[MAXZ], dlt[MAXZ], res_prev[MAXZ], bm[MAXZ][MAXZ], step[MAXZ];
    int iter = 0, rc = 0, ok = 0, have_b = 0, fresh = 0;
    for (iter = 0; iter <= maxit; iter++) {
        double mloc[MAXZ * MAXZ];
        int want_sens = !have_b;
        memcpy(phi, z, sizeof(double) * nz);
        rc = period(&md, &it, phi, ext, want_sens ? mloc : NULL);
        if (rc != 0)
            break;
        resn = 0.0;
        for (int i = 0; i < nz; i++) {
            res[i] = phi[i] - z[i];
            double r = fabs(res[i]) / (md.scale[i] + fabs(z[i]));
            if (r > resn) resn = r;
        }
        if (want_sens) {
            for (int i = 0; i < nz; i++)
                for (int j = 0; j < nz; j++)
                    bm[i][j] = mloc[i * nz + j] - (i == j ? 1.0 : 0.0);
            have_b = 1;
            fresh = 1;
        } else {
            /* Broyden update with the last step */
            double ss = 0.0;
            for (int i = 0; i < nz; i++)
                ss += step[i] * step[i];
            if (ss > 0.0)
                for (int i = 0; i < nz; i++) {
                    double bs = 0.0;
                    for (int j = 0; j < nz; j++)
                        bs += bm[i][j] * step[j];
                    double y = res[i] - res_prev[i];
                    for (int j = 0; j < nz; j++)
                        bm[i][j] += (y - bs) * step[j] / ss;
                }
            fresh = 0;
        }
        if (resn < tol) {
            ok = 1;
            break;
        }
        if (iter == maxit)
            break;
        if (resn > res_acc && !fresh) {
            /* the model failed: a fresh monodromy at this point next time */
            have_b = 0;
        }
        memcpy(z_acc, z, sizeof(double) * nz);
        res_acc = resn;
        memcpy(res_prev, res, sizeof(double) * nz);
        if (!have_b) {
            iter--; /* re-evaluate here with sensitivities; bounded by the maxit on fresh ones */
            if (iter < -1)
                break;
            have_b = 0;
            continue;
        }
        for (int i = 0; i < nz; i++)
            for (int j = 0; j < nz; j++)
                jm[i][j] = bm[i][j];
        if (lu(nz, jm, piv) != 0) {
            rc = -5;
            break;
        }
        for (int i = 0; i < nz; i++)
            dlt[i] = -res[i];
        lu_solve(nz, jm, piv, dlt);
        double mx = 0.0;
        for (int i = 0; i < nz; i++) {
            double r = fabs(dlt[i]) / (md.scale[i] * 50.0 + fabs(z[i]));
            if (r > mx) mx = r;
        }
        lam = mx > 1.0 ? 1.0 / mx : 1.0;
        for (int i = 0; i < nz; i++) {
            step[i] = lam * dlt[i];
            z[i] = z_acc[i] + step[i];
        }
    }
    if (mono && have_b)
        for (int i = 0; i < nz; i++)
            for (int j = 0; j < nz; j++)
                mono[i * nz + j] = bm[i][j] + (i == j ? 1.0 : 0.0);
    if (info) {
        info[0] = iter;
        info[1] = resn;
        info[2] = (double)it.steps;
    }
    if (rc != 0)
        return rc;
    if (!ok)
        return 1;
    /* ext holds the extremes of the last base period, started from the converged z */
    if (info)
        info[3] = resn;
    return rc;
}

/*
 * Linear surrogate for the shooting predictor: mass, stiffness and damping matrices (nd*nd,
 * row-major) and the forcing direction, with dry friction and guide friction left out and the
 * rack-pinion contact taken as engaged. The harmonic solution of these matrices is only a
 * starting guess; the steady state itself always comes from the full equations.
 */
int rig_linear(const double *par, double *mass, double *stiff, double *damp, double *force)
{
    model md;
    if (setup(&md, par, 1.0) != 0)
        return -1;
    int n = md.nd;
    double mm[MAXD][MAXD];
    if (invert(n, md.minv, mm) != 0)
        return -1;
    for (int i = 0; i < n * n; i++) {
        stiff[i] = 0.0;
        damp[i] = 0.0;
    }
    for (int k = 0; k < md.ne; k++) {
        const element *e = &md.el[k];
        double ks = 0.0, cs = 0.0;
        if (e->law == F_LIN || e->law == F_CUBIC) {
            ks = e->a;
            cs = e->law == F_LIN ? e->b : 0.0;
        } else if (e->law == F_DRY) {
            cs = e->a;
        } else if (e->law == F_CONTACT) {
            int mode = (int)par[P_BL_MODE];
            ks = mode == 3 ? 1.5 * par[P_BL_K] * sqrt(1e-5) : par[P_BL_K];
            cs = mode == 3 ? 0.0 : par[P_BL_C];
        }
        for (int i = 0; i < n; i++)
            for (int j = 0; j < n; j++) {
                stiff[i * n + j] += e->g[i] * e->g[j] * ks;
                damp[i * n + j] += e->g[i] * e->g[j] * cs;
            }
    }
    for (int i = 0; i < n; i++) {
        force[i] = md.gexc[i] * par[P_K] * par[P_A];
        for (int j = 0; j < n; j++)
            mass[i * n + j] = mm[i][j];
    }
    return 0;
}
