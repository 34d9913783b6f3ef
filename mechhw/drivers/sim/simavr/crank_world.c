/* crank_world.c - a hybrid stepper turning a crank co-simulated in MuJoCo.
 *
 * Options (read by cw_option, all SI):
 *   --mjcf FILE          MuJoCo model of the mechanism (mechhw export mjcf)
 *   --joint NAME         its crank hinge (angle 0 at design phase 0)
 *   --qpos Q0,Q1,...     initial qpos (nq numbers, loops closed; default: the model's
 *                        reference pose with the crank joint set to crank_start)
 *   --pull-out T         holding torque at standstill, N m (needed with --mjcf)
 *   --no-load-rpm R      motor rpm where the torque falls to 0 (0 = flat)
 *   --rotor-inertia J    rotor inertia, kg m^2 (5.4e-6: NEMA 17, 48 mm)
 *   --damping B          rotor viscous friction, N m s/rad, always on (2e-4)
 *   --field-damping C    electrical damping of the rotor against the field's turning,
 *                        N m s/rad, while enabled (0.02)
 *   --world-dt S         world tick, s (0: chosen from the motor's stiffness, below)
 *
 * Motor model, at the motor shaft (rotor angle th_r, commanded angle th_c = 2 pi pos / U,
 * U = steps_per_rev * microsteps, p = steps_per_rev / 4 pole pairs: the electrical period
 * is 4 full steps):
 *   tau = -T(w_r) sin(p (th_r - th_c)) - C (w_r - w_c) - B w_r        (driver enabled)
 *   tau = -B w_r                                                      (EN high: no current)
 *   T(w) = T0 max(0, 1 - |w| / w_nl)          (the linear torque-speed line)
 * w_c is the commanded speed, d(th_c)/dt low-passed over 5 ms (the step train is a
 * staircase). At constant speed the C term averages out, so the rotor lags the command by
 * asin((tau_load + B w) / T(w)) / p; a load past T(w) makes the rotor slip by whole
 * electrical periods: missed steps, from the physics.
 *
 * The crank: th_r = direction * ratio * (q - q_start), q the MuJoCo crank joint angle. The
 * rotor inertia is the crank joint's armature (J ratio^2), B and C its damping (MuJoCo
 * integrates them implicitly, implicitfast); the rest of the torque is applied to the
 * joint explicitly (qfrc_applied) once per tick; one mj_step per tick. The explicit spring
 * needs w_n dt small, w_n = sqrt(p T0 ratio^2 / M_cc) (M_cc: the crank's diagonal of the
 * mass matrix at the start, armature included, which a closed loop only adds to): the
 * automatic tick is 0.25 / w_n within [2e-5, 2.5e-4] s (4 kHz at least).
 *
 * Non-circular gear pairs: files/mjcf.py writes each one's coupling as a joint equality
 * (its slope at phase 0) and its profile as <custom><numeric name="mechhw_profile_EQ"
 * data="k p_0 .. p_{n-1}">: theta_a = k theta_b + p(theta_b) in hinge angles from the
 * reference pose (rad), p periodic, sampled at theta_b = 2 pi j / n. As
 * drivers/sim/world.py does, p is read as the periodic cubic spline through the samples,
 * and the coupling's polycoef is rewritten as its tangent line at the current theta_b
 * before every mj_step (and before the first mj_forward): exact there in value and
 * Jacobian, which is all a step evaluates of the constraint.
 */
#define _GNU_SOURCE
#include "crank_world.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>

static const char *mjcf_path, *joint_name, *qpos_text;
static double pull_out, no_load_rpm, rotor_inertia = 5.4e-6, rotor_damping = 2e-4, field_damping = 0.02;
static double tick = 0.0; /* 0: automatic */

static double num(const char *a, const char *v, double lo)
{
    char *end;
    double x = v ? strtod(v, &end) : NAN;
    if (!v || end == v || *end || !isfinite(x) || x < lo) {
        fprintf(stderr, "stepper_sim: %s needs a number >= %g, got %s\n", a, lo, v ? v : "nothing");
        exit(2);
    }
    return x;
}

int cw_option(const char *a, const char *v)
{
    if (!strcmp(a, "--mjcf"))
        mjcf_path = v;
    else if (!strcmp(a, "--joint"))
        joint_name = v;
    else if (!strcmp(a, "--qpos"))
        qpos_text = v;
    else if (!strcmp(a, "--pull-out"))
        pull_out = num(a, v, 0.0);
    else if (!strcmp(a, "--no-load-rpm"))
        no_load_rpm = num(a, v, 0.0);
    else if (!strcmp(a, "--rotor-inertia"))
        rotor_inertia = num(a, v, 0.0);
    else if (!strcmp(a, "--damping"))
        rotor_damping = num(a, v, 0.0);
    else if (!strcmp(a, "--field-damping"))
        field_damping = num(a, v, 0.0);
    else if (!strcmp(a, "--world-dt")) {
        tick = num(a, v, 0.0);
        if (tick > 1e-3) {
            fprintf(stderr, "stepper_sim: --world-dt must be <= 1e-3 s (>= 1 kHz)\n");
            exit(2);
        }
    } else
        return 0;
    if (!v) {
        fprintf(stderr, "stepper_sim: %s needs a value\n", a);
        exit(2);
    }
    return 1;
}

double cw_tick_s(void)
{
    return tick > 0 ? tick : 1e-4;
}

#ifdef MECHHW_MUJOCO
#include <mujoco/mujoco.h>

static mjModel *m;
static mjData *d;
static int qadr, dof;
static double q_start, base_damping, ratio_ = 1.0, dir_ = 1.0, poles = 50.0, usteps = 3200.0;
static double th_c_last, w_c, tau_last, first_slip_rev;
static int slipped; /* the rotor has left the electrical well it started in */
static const double wc_filter_s = 5e-3; /* s, low-pass of the commanded speed */

/* ----- non-circular couplings -------------------------------------------------------- */
#define PROFILE_PREFIX "mechhw_profile_"

typedef struct {
    int eq;                  /* its joint equality */
    int qa, qb;              /* qpos addresses of joint1 (a) and joint2 (b) */
    double k, h;             /* whole turns of a per turn of b; sample spacing, rad */
    int n;                   /* samples over one turn */
    double (*c)[4];          /* per interval j: p(2 pi j / n + t) = c0 + c1 t + c2 t^2 + c3 t^3 */
} profile_t;

static profile_t *profiles;
static int nprofiles;

/* Periodic cubic spline through y (n,) at spacing h: the second derivatives solve the
 * cyclic system s_{j-1} + 4 s_j + s_{j+1} = 6 (y_{j+1} - 2 y_j + y_{j-1}) / h^2, strictly
 * diagonally dominant (Gauss-Seidel contracts by 1/2 or better a sweep), then each interval's
 * coefficients. Returns 0 on failure (memory). */
static int spline_periodic(const double *y, int n, double h, double (*c)[4])
{
    double *s = calloc((size_t)n, sizeof(double)), *r = malloc((size_t)n * sizeof(double));
    if (!s || !r) {
        free(s), free(r);
        return 0;
    }
    double scale = 0.0;
    for (int j = 0; j < n; j++) {
        r[j] = 6.0 * (y[(j + 1) % n] - 2.0 * y[j] + y[(j + n - 1) % n]) / (h * h);
        scale = fmax(scale, fabs(r[j]));
    }
    for (int it = 0; it < 200; it++) {
        double change = 0.0;
        for (int j = 0; j < n; j++) {
            double v = (r[j] - s[(j + n - 1) % n] - s[(j + 1) % n]) / 4.0;
            change = fmax(change, fabs(v - s[j]));
            s[j] = v;
        }
        if (change <= 1e-17 * scale)
            break;
    }
    for (int j = 0; j < n; j++) {
        double y1 = y[(j + 1) % n], s1 = s[(j + 1) % n];
        c[j][0] = y[j];
        c[j][1] = (y1 - y[j]) / h - h * (2.0 * s[j] + s1) / 6.0;
        c[j][2] = s[j] / 2.0;
        c[j][3] = (s1 - s[j]) / (6.0 * h);
    }
    free(s), free(r);
    return 1;
}

/* g(x) = k x + p(x) and g'(x), x = theta_b from the reference pose (rad) */
static void profile_eval(const profile_t *p, double x, double *g, double *dg)
{
    double u = x - 2.0 * M_PI * floor(x / (2.0 * M_PI));
    int j = (int)(u / p->h);
    if (j >= p->n)
        j = p->n - 1;
    if (j < 0)
        j = 0;
    double t = u - j * p->h;
    const double *c = p->c[j];
    *g = p->k * x + ((c[3] * t + c[2]) * t + c[1]) * t + c[0];
    *dg = p->k + (3.0 * c[3] * t + 2.0 * c[2]) * t + c[1];
}

/* theta_b from the reference pose (rad), and theta_a's */
static double profile_b(const profile_t *p)
{
    return d->qpos[p->qb] - m->qpos0[p->qb];
}

static double profile_a(const profile_t *p)
{
    return d->qpos[p->qa] - m->qpos0[p->qa];
}

/* theta_a - g(theta_b), rad: how far the soft coupling is off the true profile */
static double profile_residual(const profile_t *p)
{
    double g, dg;
    profile_eval(p, profile_b(p), &g, &dg);
    return profile_a(p) - g;
}

/* Every non-circular coupling's polycoef (c0, c1) := the tangent line at the current theta_b. */
static void follow_profiles(void)
{
    for (int i = 0; i < nprofiles; i++) {
        const profile_t *p = &profiles[i];
        double x = profile_b(p), g, dg;
        profile_eval(p, x, &g, &dg);
        mjtNum *e = m->eq_data + (size_t)p->eq * mjNEQDATA;
        e[0] = g - dg * x;
        e[1] = dg;
    }
}

static void fail(const char *what, const char *msg);

/* Read the mechhw_profile_* entries of the compiled model (exits 2 on a bad one). */
static void read_profiles(void)
{
    size_t plen = strlen(PROFILE_PREFIX);
    for (int k = 0; k < m->nnumeric; k++) {
        const char *name = m->names + m->name_numericadr[k];
        if (strncmp(name, PROFILE_PREFIX, plen))
            continue;
        int eq = mj_name2id(m, mjOBJ_EQUALITY, name + plen);
        int size = m->numeric_size[k];
        if (eq < 0 || m->eq_type[eq] != mjEQ_JOINT || m->eq_obj2id[eq] < 0 || size < 5)
            fail(name, "names no joint coupling, or holds fewer than 4 samples");
        profile_t *grown = realloc(profiles, (size_t)(nprofiles + 1) * sizeof(profile_t));
        if (!grown)
            fail(name, "out of memory");
        profiles = grown;
        profile_t *p = &profiles[nprofiles];
        const mjtNum *data = m->numeric_data + m->numeric_adr[k];
        p->eq = eq;
        p->qa = m->jnt_qposadr[m->eq_obj1id[eq]];
        p->qb = m->jnt_qposadr[m->eq_obj2id[eq]];
        p->k = data[0];
        p->n = size - 1;
        p->h = 2.0 * M_PI / p->n;
        p->c = malloc((size_t)p->n * sizeof(*p->c));
        double *y = malloc((size_t)p->n * sizeof(double));
        if (!p->c || !y)
            fail(name, "out of memory");
        for (int j = 0; j < p->n; j++) {
            y[j] = data[1 + j];
            if (!isfinite(y[j]) || !isfinite(p->k))
                fail(name, "holds a number that is not finite");
        }
        if (!spline_periodic(y, p->n, p->h, p->c))
            fail(name, "out of memory");
        free(y);
        mjtNum *e = m->eq_data + (size_t)eq * mjNEQDATA;
        e[2] = e[3] = e[4] = 0.0; /* the tangent line only */
        nprofiles++;
    }
}

int cw_active(void)
{
    return m != NULL;
}

static void fail(const char *what, const char *msg)
{
    fprintf(stderr, "stepper_sim: %s: %s\n", what, msg);
    exit(2);
}

void cw_open(int steps_per_rev, int microsteps, double ratio, int direction, double crank_start)
{
    if (!mjcf_path)
        return;
    if (!joint_name)
        fail("--mjcf", "needs --joint NAME (the crank hinge)");
    if (!(pull_out > 0))
        fail("--mjcf", "needs --pull-out > 0 (the motor's torque)");
    char err[1024] = "";
    mjSpec *spec = mj_parseXML(mjcf_path, NULL, err, sizeof(err));
    if (!spec)
        fail(mjcf_path, err);
    mjsElement *el = mjs_findElement(spec, mjOBJ_JOINT, joint_name);
    mjsJoint *j = el ? mjs_asJoint(el) : NULL;
    if (!j)
        fail(mjcf_path, "no such crank joint (--joint)");
    if (j->type != mjJNT_HINGE)
        fail(mjcf_path, "the crank joint is not a hinge");
    /* the rotor, rigidly geared to the crank: its inertia reflected, in the mass matrix */
    j->armature += rotor_inertia * ratio * ratio;
    m = mj_compile(spec, NULL);
    if (!m)
        fail(mjcf_path, mjs_getError(spec));
    mj_deleteSpec(spec);
    d = mj_makeData(m);
    int jid = mj_name2id(m, mjOBJ_JOINT, joint_name);
    qadr = m->jnt_qposadr[jid];
    dof = m->jnt_dofadr[jid];
    base_damping = m->dof_damping[dof];
    if (qpos_text) {
        const char *p = qpos_text;
        for (int k = 0; k < m->nq; k++) {
            char *end;
            d->qpos[k] = strtod(p, &end);
            if (end == p || (k + 1 < m->nq && *end != ',') || (k + 1 == m->nq && *end))
                fail("--qpos", "needs nq comma-separated numbers");
            p = end + 1;
        }
    } else
        d->qpos[qadr] = 2.0 * M_PI * crank_start;
    read_profiles();
    follow_profiles();
    mj_forward(m, d);
    q_start = d->qpos[qadr];
    ratio_ = ratio;
    dir_ = direction < 0 ? -1.0 : 1.0;
    poles = steps_per_rev / 4.0;
    usteps = (double)steps_per_rev * microsteps;
    if (!(tick > 0)) {
        /* M_cc = (M e_crank)[crank] */
        mjtNum *e = calloc(2 * (size_t)m->nv, sizeof(mjtNum));
        if (!e)
            fail("--mjcf", "out of memory");
        e[dof] = 1.0;
        mj_mulM(m, d, e + m->nv, e);
        double wn = sqrt(poles * pull_out * ratio * ratio / e[m->nv + dof]);
        free(e);
        tick = fmin(2.5e-4, fmax(2e-5, 0.25 / wn));
    }
    tick = fmax(1.0, round(tick * 16e6)) / 16e6; /* whole AVR cycles (16 MHz) */
    m->opt.timestep = tick;
}

static double rotor_angle(void)
{
    return dir_ * ratio_ * (d->qpos[qadr] - q_start);
}

void cw_step(int64_t motor_pos, int enabled)
{
    double th_c = 2.0 * M_PI * (double)motor_pos / usteps;
    /* commanded speed: the staircase's slope, low-passed */
    w_c += ((th_c - th_c_last) / tick - w_c) * (tick / (wc_filter_s + tick));
    th_c_last = th_c;
    double th_r = rotor_angle(), w_r = dir_ * ratio_ * d->qvel[dof];
    double tau = 0.0, c = 0.0;
    if (enabled) {
        double T = pull_out;
        if (no_load_rpm > 0) {
            T *= 1.0 - fabs(w_r) * 60.0 / (2.0 * M_PI) / no_load_rpm;
            if (T < 0)
                T = 0;
        }
        tau = -T * sin(poles * (th_r - th_c)) + field_damping * w_c;
        c = field_damping;
    }
    tau_last = tau - (c + rotor_damping) * w_r;
    /* torque at the crank = ratio * direction * torque at the motor; damping by ratio^2 */
    m->dof_damping[dof] = base_damping + (c + rotor_damping) * ratio_ * ratio_;
    d->qfrc_applied[dof] = dir_ * ratio_ * tau;
    follow_profiles();
    mj_step(m, d);
    if (!slipped && fabs(poles * (th_c - rotor_angle())) > M_PI) {
        slipped = 1; /* past the unstable equilibrium, half an electrical period: a slip begins */
        first_slip_rev = cw_crank_rev();
    }
}

double cw_crank_rev(void)
{
    return d->qpos[qadr] / (2.0 * M_PI);
}

int64_t cw_slip_usteps(int64_t motor_pos)
{
    return (int64_t)llround((double)motor_pos - rotor_angle() * usteps / (2.0 * M_PI));
}

int64_t cw_slip_periods(int64_t motor_pos)
{
    return (int64_t)llround((2.0 * M_PI * (double)motor_pos / usteps - rotor_angle()) * poles / (2.0 * M_PI));
}

void cw_print_fields(FILE *f, int64_t motor_pos)
{
    if (!m) {
        fprintf(f, ", \"world\": false");
        return;
    }
    fprintf(f, ", \"world\": true, \"lag_usteps\": %.6f, \"slip_periods\": %lld, \"crank_speed_rps\": %.9f, "
               "\"motor_torque_Nm\": %.9f, \"world_time_s\": %.9f, \"world_dt_s\": %.9g, \"first_slip_rev\": ",
            (double)motor_pos - rotor_angle() * usteps / (2.0 * M_PI), (long long)cw_slip_periods(motor_pos),
            d->qvel[dof] / (2.0 * M_PI), tau_last, d->time, tick);
    if (slipped)
        fprintf(f, "%.9f", first_slip_rev);
    else
        fprintf(f, "null");
    /* each non-circular coupling: [theta_a, theta_b, theta_a - g(theta_b)], rad from the
     * reference pose (the joints' angles, and how far the soft coupling is off its profile) */
    fprintf(f, ", \"noncircular\": {");
    for (int i = 0; i < nprofiles; i++) {
        const profile_t *p = &profiles[i];
        fprintf(f, "%s\"%s\": [%.12g, %.12g, %.6g]", i ? ", " : "", m->names + m->name_eqadr[p->eq],
                profile_a(p), profile_b(p), profile_residual(p));
    }
    fprintf(f, "}");
}

#else /* built without MuJoCo: only the ideal crank (no load) */

int cw_active(void)
{
    return 0;
}

void cw_open(int steps_per_rev, int microsteps, double ratio, int direction, double crank_start)
{
    (void)steps_per_rev, (void)microsteps, (void)ratio, (void)direction, (void)crank_start;
    if (mjcf_path) {
        fprintf(stderr, "stepper_sim: --mjcf: this harness was built without MuJoCo "
                        "(make MUJOCO_DIR=<the mujoco package directory>)\n");
        exit(2);
    }
}

void cw_step(int64_t motor_pos, int enabled)
{
    (void)motor_pos, (void)enabled;
}

double cw_crank_rev(void)
{
    return 0.0;
}

int64_t cw_slip_usteps(int64_t motor_pos)
{
    (void)motor_pos;
    return 0;
}

int64_t cw_slip_periods(int64_t motor_pos)
{
    (void)motor_pos;
    return 0;
}

void cw_print_fields(FILE *f, int64_t motor_pos)
{
    (void)motor_pos;
    fprintf(f, ", \"world\": false");
}
#endif
