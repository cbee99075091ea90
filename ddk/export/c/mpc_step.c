/* One DDK-MPC control step in C with DAQP, from a file `ddk export mpc` wrote.
 *
 * It does what ddk.mpc.DdkTracker.step does with a constant read-out: the state and the
 * reference into the vehicle frame at the current pose, normalised; z0 = encode(s_n); the QP's
 * q and bounds for this step; DAQP; the first move denormalised and clipped to the actuators.
 *
 * Build (DAQP's C sources from its sdist, MIT licence; see ddk/export/c/README.md):
 *   gcc -O2 -I daqp/csrc/include mpc_step.c daqp/csrc/src/[a-z]*.c -lm -o mpc_step
 * Use:  mpc_step ddk_mpc.bin < steps.txt
 * Each input line: the state (6), the reference s_{k+1}..s_{k+Np} (Np x 6, row by row) and
 * u_prev (n), physical, whitespace-separated. Each output line: the control (n) and DAQP's exit
 * flag (> 0 solved; otherwise u_prev held, clipped, as the Python controller's first fallback).
 */
#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "api.h"

#define MAX_ARRAYS 128

typedef struct { char name[33]; uint32_t ndim, dims[2]; double *v; } Array;
static Array arrays[MAX_ARRAYS];
static uint32_t n_arrays;

static void die(const char *what, const char *name) { fprintf(stderr, "mpc_step: %s %s\n", what, name); exit(2); }

static void read_file(const char *path) {
    FILE *f = fopen(path, "rb");
    char magic[8];
    if (!f) die("cannot open", path);
    if (fread(magic, 1, 8, f) != 8 || memcmp(magic, "DDKMPC1\0", 8)) die("not a DDK-MPC export:", path);
    if (fread(&n_arrays, 4, 1, f) != 1 || n_arrays > MAX_ARRAYS) die("bad array count in", path);
    for (uint32_t i = 0; i < n_arrays; i++) {
        Array *a = &arrays[i];
        size_t size = 1;
        memset(a, 0, sizeof *a);
        if (fread(a->name, 1, 32, f) != 32 || fread(&a->ndim, 4, 1, f) != 1 || a->ndim > 2) die("truncated", path);
        if (a->ndim && fread(a->dims, 4, a->ndim, f) != a->ndim) die("truncated", path);
        for (uint32_t d = 0; d < a->ndim; d++) size *= a->dims[d];
        a->v = malloc(sizeof(double) * (size ? size : 1));
        if (fread(a->v, sizeof(double), size, f) != size) die("truncated", path);
    }
    fclose(f);
}

static double *get(const char *name) {
    for (uint32_t i = 0; i < n_arrays; i++)
        if (!strcmp(arrays[i].name, name)) return arrays[i].v;
    die("missing array", name);
    return NULL;
}
static int geti(const char *name) { return (int)get(name)[0]; }
static Array *arr(const char *name) {
    for (uint32_t i = 0; i < n_arrays; i++)
        if (!strcmp(arrays[i].name, name)) return &arrays[i];
    die("missing array", name);
    return NULL;
}

/* numpy's unwrap of one sequence, in place (period 2 pi) */
static void unwrap(double *p, int len) {
    double corr = 0.0;
    for (int i = 1; i < len; i++) {
        double dd = p[i] - (p[i - 1] - corr);  /* the raw step, before this loop's correction */
        double ddmod = fmod(fmod(dd + M_PI, 2 * M_PI) + 2 * M_PI, 2 * M_PI) - M_PI;
        if (ddmod == -M_PI && dd > 0) ddmod = M_PI;
        double c = (fabs(dd) < M_PI) ? 0.0 : ddmod - dd;
        corr += c;
        p[i] += corr;
    }
}

static double act(int code, double a) {
    switch (code) {
        case 1: return a > 0 ? a : expm1(a);
        case 2: return a > 0 ? a : 0.0;
        case 3: return tanh(a);
        default: return a;
    }
}

int main(int argc, char **argv) {
    if (argc != 2) { fprintf(stderr, "usage: mpc_step FILE < steps.txt\n"); return 2; }
    read_file(argv[1]);
    const int K = geti("K"), m = geti("m"), n = geti("n"), n_p = geti("n_p"), n_c = geti("n_c");
    const int nu = n_c * n, nv = nu + 1, rows = arr("A")->dims[0], L = geti("layers");
    const double *sc = get("state_center"), *ss = get("state_scale"), *cc = get("control_center"), *cs = get("control_scale");
    const double *q_phi = get("q_phi"), *q_ref = get("q_ref"), *offset = get("offset"), *C = get("C"), *dd = get("d");
    const double *bl0 = get("blower"), *bu0 = get("bupper"), *act_code = get("act");
    double *state = malloc(sizeof(double) * m), *ref = malloc(sizeof(double) * n_p * m), *u_prev = malloc(sizeof(double) * n);
    double *s_n = malloc(sizeof(double) * m), *z = malloc(sizeof(double) * K), *phi = malloc(sizeof(double) * (K + n));
    double *yaw = malloc(sizeof(double) * n_p), *e = malloc(sizeof(double) * n_p * m), *f = malloc(sizeof(double) * nv);
    double *bl = malloc(sizeof(double) * (nv + rows)), *bu = malloc(sizeof(double) * (nv + rows)), *x = malloc(sizeof(double) * nv);
    double *lam = malloc(sizeof(double) * (nv + rows)), h[2][1024];

    DAQPSettings settings;
    daqp_default_settings(&settings);
    settings.iter_limit = geti("iter_limit");
    DAQPProblem qp = {nv, nv + rows, nv, get("H"), f, get("A"), bu, bl, NULL, NULL, 0, 0};
    int *sense = calloc(nv + rows, sizeof(int));
    qp.sense = sense;

    for (;;) {
        int ok = 1;
        for (int i = 0; i < m && ok; i++) ok = scanf("%lf", &state[i]) == 1;
        for (int i = 0; i < n_p * m && ok; i++) ok = scanf("%lf", &ref[i]) == 1;
        for (int i = 0; i < n && ok; i++) ok = scanf("%lf", &u_prev[i]) == 1;
        if (!ok) break;
        /* Alg. 2 step 3: the current pose becomes the origin (ddk.mpc.in_current_frame) */
        const double xo = state[0], yo = state[1], po = state[2], c = cos(po), s = sin(po);
        for (int i = 0; i < m; i++) s_n[i] = ((i < 3 ? 0.0 : state[i]) - sc[i]) / ss[i];
        for (int i = 0; i < n_p; i++) yaw[i] = ref[i * m + 2] - po;
        unwrap(yaw, n_p);
        const double wrap = 2 * M_PI * nearbyint(yaw[0] / (2 * M_PI));
        for (int i = 0; i < n_p; i++) {
            const double dx = ref[i * m] - xo, dy = ref[i * m + 1] - yo;
            double r[6] = {c * dx + s * dy, -s * dx + c * dy, yaw[i] - wrap, 0, 0, 0};
            for (int j = 3; j < m; j++) r[j] = ref[i * m + j];
            for (int j = 0; j < m; j++) e[i * m + j] = (r[j] - sc[j]) / ss[j];  /* r_n, then r_n - offset */
        }
        /* z0 = [s_n; encoder(s_n)] */
        int k = 0, width = m;
        if (geti("concat_state")) for (int i = 0; i < m; i++) z[k++] = s_n[i];
        memcpy(h[0], s_n, sizeof(double) * m);
        for (int l = 0; l < L; l++) {
            char wn[32], bn[32];
            snprintf(wn, sizeof wn, "enc_W%d", l);
            snprintf(bn, sizeof bn, "enc_b%d", l);
            const Array *W = arr(wn);
            const double *b = get(bn);
            const int out = W->dims[0];
            for (int o = 0; o < out; o++) {
                double a = b[o];
                for (int i = 0; i < width; i++) a += W->v[o * width + i] * h[l % 2][i];
                h[(l + 1) % 2][o] = act((int)act_code[l], a);
            }
            width = out;
        }
        if (L) for (int i = 0; i < width; i++) z[k++] = h[L % 2][i];
        if (geti("anchor"))  /* r_n -= s_n - (C z0 + d) */
            for (int j = 0; j < m; j++) {
                double y = dd[j];
                for (int i = 0; i < K; i++) y += C[j * K + i] * z[i];
                for (int i = 0; i < n_p; i++) e[i * m + j] -= s_n[j] - y;
            }
        for (int i = 0; i < n_p * m; i++) e[i] -= offset[i];
        double *u_prev_n = phi + K;
        memcpy(phi, z, sizeof(double) * K);
        for (int i = 0; i < n; i++) u_prev_n[i] = (u_prev[i] - cc[i]) / cs[i];
        for (int r = 0; r < nu; r++) {
            double a = 0.0;
            for (int i = 0; i < K + n; i++) a += q_phi[r * (K + n) + i] * phi[i];
            for (int i = 0; i < n_p * m; i++) a -= q_ref[r * n_p * m + i] * e[i];
            f[r] = a;
        }
        f[nu] = 0.0;
        memcpy(bl, bl0, sizeof(double) * (nv + rows));
        memcpy(bu, bu0, sizeof(double) * (nv + rows));
        for (int r = 0; r < nu; r++) { bl[nv + r] -= u_prev_n[r % n]; bu[nv + r] -= u_prev_n[r % n]; }  /* u_min - u_prev <= T dU */
        memset(sense, 0, sizeof(int) * (nv + rows));
        DAQPResult res = {x, lam};
        daqp_quadprog(&res, &qp, &settings);
        for (int i = 0; i < n; i++) {
            double un = res.exitflag > 0 ? u_prev_n[i] + x[i] : fmin(fmax(u_prev_n[i], get("u_min_n")[i]), get("u_max_n")[i]);
            double u = un * cs[i] + cc[i];
            u = fmin(fmax(u, get("u_phys_min")[i]), get("u_phys_max")[i]);
            printf("%.17g ", u);
        }
        printf("%d\n", res.exitflag);
    }
    return 0;
}
