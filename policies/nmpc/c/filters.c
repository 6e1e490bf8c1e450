/* ---- the applied command's filters: policies/nmpc/c/filters.c ----
   The C of jaco_env.kinematics.speed_filter, speed_filter_lagging and ground_filter,
   chained as policies/nmpc/command_filter.py chains them (the same arithmetic, in C: the
   Python versions stay the uncompiled path and the reference of the tests).
   jt is the transposed EE Jacobian (6 x 6, row-major: row j is joint j's twist). */

/* the EE twist (6,) of joint velocities u (6,) */
static void fl_twist(const double *u, const double *jt, double *tw)
{
    for (int k = 0; k < 6; ++k) {
        double s = 0.0;
        for (int j = 0; j < 6; ++j) s += u[j] * jt[j * 6 + k];
        tw[k] = s;
    }
}

/* speed_filter: scale u so that its twist keeps both limits (INFINITY: none) */
static void fl_speed(double *u, const double *jt, double vmax, double wmax)
{
    double tw[6];
    fl_twist(u, jt, tw);
    double scale = 1.0;
    const double v = sqrt(tw[0] * tw[0] + tw[1] * tw[1] + tw[2] * tw[2]);
    if (v > vmax) scale = vmax / v;
    const double w = sqrt(tw[3] * tw[3] + tw[4] * tw[4] + tw[5] * tw[5]);
    if (w * scale > wmax) scale = wmax / w;
    if (scale < 1.0)
        for (int j = 0; j < 6; ++j) u[j] *= scale;
}

/* speed_filter_lagging: scale u until every corner of the box between qv and u keeps
   the limits (corners whose measured part alone breaks a limit are left out), then
   fl_speed */
static void fl_lagging(double *u, const double *qv, const double *jt, double vmax, double wmax)
{
    const double lim[2] = {vmax, wmax};
    double bound[2] = {0.0, 0.0};
    for (int j = 0; j < 6; ++j) {
        const double m = fmax(fabs(qv[j]), fabs(u[j]));
        for (int g = 0; g < 2; ++g) {
            const double *c = jt + j * 6 + 3 * g;
            bound[g] += m * sqrt(c[0] * c[0] + c[1] * c[1] + c[2] * c[2]);
        }
    }
    if (bound[0] <= lim[0] && bound[1] <= lim[1]) {
        fl_speed(u, jt, vmax, wmax);
        return;
    }
    double a_joint[6][6], d_joint[6][6], a_all[6] = {0.0};
    for (int j = 0; j < 6; ++j)
        for (int k = 0; k < 6; ++k) {
            a_joint[j][k] = qv[j] * jt[j * 6 + k];
            d_joint[j][k] = u[j] * jt[j * 6 + k];
            a_all[k] += a_joint[j][k];
        }
    double s_min = INFINITY;
    for (int b = 0; b < 64; ++b) {
        double a[6], d[6];
        for (int k = 0; k < 6; ++k) {
            double sa = 0.0, sd = 0.0;
            for (int j = 0; j < 6; ++j)
                if ((b >> j) & 1) {
                    sa += a_joint[j][k];
                    sd += d_joint[j][k];
                }
            a[k] = a_all[k] - sa;
            d[k] = sd;
        }
        for (int g = 0; g < 2; ++g) {
            if (isinf(lim[g])) continue;
            const double *ag = a + 3 * g, *dg = d + 3 * g;
            const double aa = ag[0] * ag[0] + ag[1] * ag[1] + ag[2] * ag[2];
            const double dd = dg[0] * dg[0] + dg[1] * dg[1] + dg[2] * dg[2];
            const double ad = ag[0] * dg[0] + ag[1] * dg[1] + ag[2] * dg[2];
            const double lim2 = lim[g] * lim[g];
            if (aa <= lim2 && dd > 1e-18) {
                const double disc = fmax(ad * ad - dd * (aa - lim2), 0.0);
                const double r = (sqrt(disc) - ad) / dd;
                if (r < s_min) s_min = r;
            }
        }
    }
    if (s_min < 1.0) {
        const double s = fmax(0.0, s_min);
        for (int j = 0; j < 6; ++j) u[j] *= s;
    }
    fl_speed(u, jt, vmax, wmax);
}

/* ground_filter: the least-norm raise of u's vertical EE speed to the barrier's */
static void fl_ground(double *u, double ee_z, const double *jt, double zmin, double tau)
{
    const double need = (zmin - ee_z) / tau;
    double vz = 0.0, nn = 0.0;
    for (int j = 0; j < 6; ++j) {
        vz += u[j] * jt[j * 6 + 2];
        nn += jt[j * 6 + 2] * jt[j * 6 + 2];
    }
    if (vz < need && nn > 1e-12) {
        const double f = (need - vz) / nn;
        for (int j = 0; j < 6; ++j) u[j] += f * jt[j * 6 + 2];
    }
}

/* CommandFilter.apply on u (6,), in place: clipped to [lo, hi], then the filters.
   cfg (6,): the linear and angular
   speed limits (INFINITY: none), lagging (1: qvel given, 0: u alone), ground (1: the
   barrier on), its height (m) and time constant (s); lo, hi: the joint speed bounds,
   applied first and again after the barrier (as the Python chain does). */
void nmpc_command_filter(double *u, const double *qvel, const double *jt, const double *ee_pos,
                         const double *cfg, const double *lo, const double *hi)
{
    const double vmax = cfg[0], wmax = cfg[1];
    const int limited = !(isinf(vmax) && isinf(wmax));
    for (int j = 0; j < 6; ++j) u[j] = fmin(fmax(u[j], lo[j]), hi[j]);
    if (limited) {
        if (cfg[2] != 0.0)
            fl_lagging(u, qvel, jt, vmax, wmax);
        else
            fl_speed(u, jt, vmax, wmax);
    }
    if (cfg[3] != 0.0) {
        fl_ground(u, ee_pos[2], jt, cfg[4], cfg[5]);
        if (limited) fl_speed(u, jt, vmax, wmax);
        for (int j = 0; j < 6; ++j) u[j] = fmin(fmax(u[j], lo[j]), hi[j]);
    }
}
