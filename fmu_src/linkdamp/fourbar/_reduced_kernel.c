/* Compiled step of the reduced four-bar (linkdamp.fourbar.reduced, kernel.py): the same arithmetic as
 * ReducedFourBarModel._geometry_at / _damping_of / outputs and ReducedIntegrator.step (Sec. 4/5:
 * Eq. (14), the iteration of Eq. (15)/(16), the Pade exponential with scaling and squaring), written
 * once in C for the FMU's default configuration (kinetostatic or no geometric stiffness; constant,
 * parabolic or exponential loss factor). The Python code is the reference; tests/test_reduced_kernel.py
 * compares the two. C99 with libm only (and the GNU C vector extensions where the compiler has them: the
 * same bits without): compiled at build time into the FMU, loaded by ctypes.
 *
 * Differences of association (rounding only): Gamma is applied to a vector as
 * (I + Phi_(j-1)) ... (I + Phi_0) Gamma_h v instead of forming Gamma by the squarings
 * (Gamma_2h = Gamma_h + Phi_h Gamma_h), with Gamma_h v = (E - O)^-1 (2 h_s P v) from the kept LU
 * factors and the last levels' Phi_k v as repeated products Phi_L (... (Phi_L v)) (phi_levels); the
 * damping C = C_lin + S^T diag(d) S / omega is applied to a vector as C_lin v + S^T (d S v) / omega where
 * only C v is needed (the outputs, the step-mean torque), and in the later passes of the forcing iteration
 * (C - C1) qd as (S T)^T ((d - d1) (S T qd)) / omega instead of (C - C1) formed. With condensed
 * directions (nc > 0, ReducedFourBarModel(condense_above=...)) the step is that of the slow coordinates
 * (ReducedIntegrator._python_step), its damping T^T C_lin T + (S T)^T diag(d) (S T) / omega. ldk_advance
 * is one call per internal step of the FMU (the step, its step-mean crank torque, the outputs at its end),
 * which hands the step's midpoint and end geometries on to the torque and the outputs; the crank angle's
 * part of the matrices is kept for the last few angles (the angle cache), which changes no bit. The
 * structure's zeros are skipped where that keeps the bits: the joint B is the only node whose
 * translations turn with the links, so the other elements' rotating parts are zero (g_turns), and the
 * top block row of the state matrix is diagonal (square_state, state_times). Rounding only, too: the
 * axial forces' harmonics cos(i theta), sin(i theta) by rotations (angle_fill), the outputs' accelerations
 * M^-1 (p - C q' - K q) and the step-mean torque's K^-1 by Cholesky factors (M and K are symmetric positive
 * definite; the step's solves keep lu's partial pivoting, as numpy.linalg.solve). As in the Python code: the damping's amplitudes
 * sqrt(x^2 + v^2) (hypot's value to an ulp), the step-mean torque's mean term with q'' = dq'/h (outputs.py).
 *
 * With m->reuse_tol > 0 (ReducedIntegrator(exponential_reuse=...), iteration 1 only) a step may take the
 * exponential of an earlier step whose state matrix F_k is close to its own F (kept_exponential): the key
 * (dt, F_k) is the integrator's state (m->expo_keys, written here, committed by the caller once the step is
 * taken), its exponential a function of it kept in the workspace (computed again from the key where it is not
 * at hand: the same bits) and applied as Gamma = F_k^-1 (e^(F_k dt) - I) (gamma_kept: a product with e^(F_k dt)
 * and a solve with F_k's blocks per pass); the passes add the response to the defect (F - F_k) (y - y0), taken
 * linear over the step, through the same Gamma (step_core). With reuse_tol = 0 none of it runs: the bits are
 * those without it.
 *
 * All arrays are row-major float64. Return codes: LDK_OK (converged or one pass of a linear system),
 * LDK_NOT_CONVERGED, and failures (LDK_FAIL_*), for which the caller re-takes the step with the Python
 * code (its exact messages and exceptions).
 */
#include <math.h>
#include <stddef.h>
#include <string.h>

/* 1 if the processor has AVX2 (and the system saves its registers), else 0 (also where this is not x86 with GNU
 * C). kernel.py builds this file twice into one library on x86-64, the second time with -mavx2 (its functions
 * renamed ldk_*_avx2: the same operations in the same order, without fused multiply-adds, so the same bits),
 * and calls those where this is 1. */
int ldk_cpu_avx2(void)
{
#if defined(__GNUC__) && (defined(__x86_64__) || defined(__i386__))
    __builtin_cpu_init();
    return __builtin_cpu_supports("avx2") ? 1 : 0;
#else
    return 0;
#endif
}

#define LDK_OK 0
#define LDK_NOT_CONVERGED 1
#define LDK_FAIL 2

#define LDK_PI 3.141592653589793   /* math.pi */
#define LDK_SAME_STEP 1e-9          /* kept_exponential: steps this close (relative) are the same step
                                     * (ReducedIntegrator's SAME_STEP) */

typedef struct {
    int r;            /* basis size */
    int n_el;         /* elements per link N */
    int ng;           /* Gauss points per element */
    int law;          /* 0 constant loss (no state-dependent damping), 1 parabolic, 2 exponential */
    int reading;      /* 0 amplitude, 1 instantaneous */
    int stiffness;    /* 0 K = K_e, 1 kinetostatic K_G from the trigonometric interpolant */
    int harmonics;    /* K of the interpolants (2K + 1 coefficients) */
    int omega_grid;   /* 0: omega fixed (omega_value), else the grid size */
    int iteration;    /* 0 exponential (a new exponential per pass), 1 forcing */
    int max_passes;
    int kc;           /* Pade coefficient columns */
    int np;           /* r (r + 1) / 2: the symmetric matrices' upper triangles, as the tensors store them */
    int nc;           /* directions condensed statically (the last nc of the basis; 0: none) */
    int nz_c, nz_r, nz_t;   /* the outputs' feature columns with a coefficient not 0: of out_c, of out_r, of
                             * out_c's torque rows (3, 4) */
    double law_c[3];  /* parabolic: c2, c1, c0; exponential: a, b */
    double half_h;    /* rocker half height [m] */
    double omega_value;
    double tol;
    double crank, coupler, rocker, frame;   /* link lengths [m] */
    const int *tri;         /* (2, np): flat index (i, j) of the upper triangle's entries, then of (j, i) */
    const double *T_mkc;    /* (10, 3 np): M, K_e, omega C_lin per distinct product of aa (ReducedFourBarModel._FOLD) */
    const double *Tp;       /* (26, r) */
    const double *TG;       /* (2 N 9, np): the elements' geometric stiffness per unit axial force, (link, e, ab) */
    const double *axial_f;  /* (2K+1, 4 N) */
    const double *SP;       /* (3, n_strain r) */
    const double *cw;       /* (2, ng): the rocker's damping weights E A L_e w_j, E I L_e w_j (S^T diag(d) S) */
    const double *out_c;    /* (5, nf) */
    const double *out_r;    /* (3, nf) */
    const double *omega_nodes;  /* (omega_grid,) */
    const double *coef;     /* (2, kc) */
    const double *scale;    /* (2 r,) balancing s: F_B = D^-1 F D */
    double *work;           /* workspace, ldk_workspace(r, N, ng, K) doubles */
    double *keep;           /* the crank state's matrices kept for the outputs, ldk_keep_size(r, N, ng) doubles,
                             * shared by the model's views (NULL: none) */
    const int *g_turns;     /* (2 N,): 0 where the element's TG rows of the rotating parts (ab != 00) are all zero
                             * (the elements away from the joint B): its G_e is 0 + TG[(link, e, 00)] */
    const double *mkc0;     /* (3 np): the constant part of M (with the lumped mass), K_e, omega C_lin */
    const int *z_cols;      /* (nz_c + nz_r + nz_t, 4): those columns (ascending in each set, the sets in turn),
                             * each as outputs_of's term: kind (0 a q, 1 axial a q, 2 a qdd, 3 a qd / omega, 4 kk),
                             * index into a, into q, qdd, qd or kk, into the axial forces */
    const double *z_out;    /* (5 nz_c + 3 nz_r + 2 nz_t): out_c, out_r and out_c's rows 3, 4 at those columns */
    double reuse_tol;       /* the exponential's reuse tolerance tau (iteration 1 only; 0: a new exponential per step) */
    double *expo_keys;      /* the kept exponential's key, the integrator's state (NULL with tau = 0): [current slot
                             * (-1: none, 0, 1), the slot a new exponential was written to, then two slots of
                             * (dt, n2, s (n2, room for 2 r), F (n2 x n2, room for (2 r)^2))]; kept_exponential */
    const double *SPt;      /* (3, r, ns): SP's blocks transposed (NULL: S^T by transposing S) */
} ldk_model;

/* ------------------------------------------------------------------ small dense algebra */
/* Two doubles operated on together (one SSE2 / NEON register with the GNU C vector extensions of gcc and
 * clang, else -- or with LDK_SCALAR_PAIRS defined -- a pair of scalars): each lane is one element's own
 * multiply and add, separately rounded (ISO C: no contraction), so the bits are those of the scalar loops
 * in the same order (tests/test_reduced_kernel.py compares the two builds). */
#if defined(__GNUC__) && !defined(LDK_SCALAR_PAIRS)
typedef double v2 __attribute__((vector_size(16)));
static inline v2 v2_splat(double x) { v2 v = {x, x}; return v; }
static inline v2 v2_load(const double *p) { v2 v; memcpy(&v, p, sizeof v); return v; }
static inline void v2_store(double *p, v2 v) { memcpy(p, &v, sizeof v); }
static inline v2 v2_add(v2 a, v2 b) { return a + b; }
static inline v2 v2_mul(v2 a, v2 b) { return a * b; }
static inline v2 v2_madd(v2 s, v2 a, v2 b) { return s + a * b; }      /* s + a b per lane */
static inline v2 v2_msub(v2 s, v2 a, v2 b) { return s - a * b; }      /* s - a b per lane */
#else
typedef struct { double x0, x1; } v2;
static inline v2 v2_splat(double x) { v2 v = {x, x}; return v; }
static inline v2 v2_load(const double *p) { v2 v = {p[0], p[1]}; return v; }
static inline void v2_store(double *p, v2 v) { p[0] = v.x0; p[1] = v.x1; }
static inline v2 v2_add(v2 a, v2 b) { v2 v = {a.x0 + b.x0, a.x1 + b.x1}; return v; }
static inline v2 v2_mul(v2 a, v2 b) { v2 v = {a.x0 * b.x0, a.x1 * b.x1}; return v; }
static inline v2 v2_madd(v2 s, v2 a, v2 b) { v2 v = {s.x0 + a.x0 * b.x0, s.x1 + a.x1 * b.x1}; return v; }
static inline v2 v2_msub(v2 s, v2 a, v2 b) { v2 v = {s.x0 - a.x0 * b.x0, s.x1 - a.x1 * b.x1}; return v; }
#endif

/* Four doubles operated on together: one AVX register where the compiler targets AVX (the library's AVX2
 * variant, kernel.py), else two pairs; the same lanes' operations, so the same bits either way. */
#if defined(__GNUC__) && !defined(LDK_SCALAR_PAIRS) && defined(__AVX__)
typedef double v4 __attribute__((vector_size(32)));
static inline v4 v4_splat(double x) { v4 v = {x, x, x, x}; return v; }
static inline v4 v4_load(const double *p) { v4 v; memcpy(&v, p, sizeof v); return v; }
static inline void v4_store(double *p, v4 v) { memcpy(p, &v, sizeof v); }
static inline v4 v4_add(v4 a, v4 b) { return a + b; }
static inline v4 v4_mul(v4 a, v4 b) { return a * b; }
static inline v4 v4_madd(v4 s, v4 a, v4 b) { return s + a * b; }
static inline v4 v4_msub(v4 s, v4 a, v4 b) { return s - a * b; }
#else
typedef struct { v2 lo, hi; } v4;
static inline v4 v4_splat(double x) { v4 v = {v2_splat(x), v2_splat(x)}; return v; }
static inline v4 v4_load(const double *p) { v4 v = {v2_load(p), v2_load(p + 2)}; return v; }
static inline void v4_store(double *p, v4 v) { v2_store(p, v.lo); v2_store(p + 2, v.hi); }
static inline v4 v4_add(v4 a, v4 b) { v4 v = {v2_add(a.lo, b.lo), v2_add(a.hi, b.hi)}; return v; }
static inline v4 v4_mul(v4 a, v4 b) { v4 v = {v2_mul(a.lo, b.lo), v2_mul(a.hi, b.hi)}; return v; }
static inline v4 v4_madd(v4 s, v4 a, v4 b) { v4 v = {v2_madd(s.lo, a.lo, b.lo), v2_madd(s.hi, a.hi, b.hi)}; return v; }
static inline v4 v4_msub(v4 s, v4 a, v4 b) { v4 v = {v2_msub(s.lo, a.lo, b.lo), v2_msub(s.hi, a.hi, b.hi)}; return v; }
#endif

/* y = x a (y (n,), a k x n of row stride lda, x[i incx] the i-th of x): each y_j = x_0 a_0j + x_1 a_1j + ...
 * summed in the order of the rows from 0.0, eight (then four, two, one) columns in registers; for a symmetric a
 * (its mirrored entries equal, as the assembled M, K, C_lin) the same bits as matvec(n, n, a, x, y) */
static void rows_sum(int n, int k, int lda, const double *restrict x, int incx, const double *restrict a,
                     double *restrict y)
{
    int j = 0;
    for (; j + 8 <= n; j += 8) {
        const v4 z = v4_splat(0.0);
        v4 s0 = z, s1 = z;
        for (int i = 0; i < k; i++) {
            const double *ai = a + (size_t)i * lda + j;
            const v4 xi = v4_splat(x[(size_t)i * incx]);
            s0 = v4_madd(s0, xi, v4_load(ai)); s1 = v4_madd(s1, xi, v4_load(ai + 4));
        }
        v4_store(y + j, s0); v4_store(y + j + 4, s1);
    }
    if (j + 4 <= n) {
        v4 s0 = v4_splat(0.0);
        for (int i = 0; i < k; i++) s0 = v4_madd(s0, v4_splat(x[(size_t)i * incx]), v4_load(a + (size_t)i * lda + j));
        v4_store(y + j, s0);
        j += 4;
    }
    for (; j + 2 <= n; j += 2) {
        v2 s0 = v2_splat(0.0);
        for (int i = 0; i < k; i++) s0 = v2_madd(s0, v2_splat(x[(size_t)i * incx]), v2_load(a + (size_t)i * lda + j));
        v2_store(y + j, s0);
    }
    for (; j < n; j++) {
        double s0 = 0.0;
        for (int i = 0; i < k; i++) s0 += x[(size_t)i * incx] * a[(size_t)i * lda + j];
        y[j] = s0;
    }
}

/* rows_sum of two vectors x, x2 (incx 1) with the same a into y, y2 (the same bits), a's rows loaded once */
static void rows_sum2(int n, int k, int lda, const double *restrict x, const double *restrict x2,
                      const double *restrict a, double *restrict y, double *restrict y2)
{
    int j = 0;
    for (; j + 8 <= n; j += 8) {
        const v4 z = v4_splat(0.0);
        v4 s0 = z, s1 = z, t0 = z, t1 = z;
        for (int i = 0; i < k; i++) {
            const double *ai = a + (size_t)i * lda + j;
            const v4 xi = v4_splat(x[i]), ui = v4_splat(x2[i]), b0 = v4_load(ai), b1 = v4_load(ai + 4);
            s0 = v4_madd(s0, xi, b0); s1 = v4_madd(s1, xi, b1);
            t0 = v4_madd(t0, ui, b0); t1 = v4_madd(t1, ui, b1);
        }
        v4_store(y + j, s0); v4_store(y + j + 4, s1); v4_store(y2 + j, t0); v4_store(y2 + j + 4, t1);
    }
    if (j < n) {
        rows_sum(n - j, k, lda, x, 1, a + j, y + j);
        rows_sum(n - j, k, lda, x2, 1, a + j, y2 + j);
    }
}

/* y_i = x_i a for the m rows i of x (row i: x[i ldx + l incx], l < k), a k x n of row stride lda, y m x n of
 * row stride ldy: each y_ij = x_i0 a_0j + x_i1 a_1j + ... summed in the order of l from 0.0 (the bits of
 * rows_sum on each row), two rows and eight (then four, two, one) columns at a time in registers */
static void rows_times(int m, int n, int k, const double *restrict x, int ldx, int incx, const double *restrict a,
                       int lda, double *restrict y, int ldy)
{
    int i = 0;
    for (; i + 2 <= m; i += 2) {
        const double *x0 = x + (size_t)i * ldx, *x1 = x0 + ldx;
        double *y0 = y + (size_t)i * ldy, *y1 = y0 + ldy;
        int j = 0;
        for (; j + 8 <= n; j += 8) {
            const v4 z = v4_splat(0.0);
            v4 s00 = z, s01 = z, s10 = z, s11 = z;
            for (int l = 0; l < k; l++) {
                const double *al = a + (size_t)l * lda + j;
                const v4 u0 = v4_splat(x0[(size_t)l * incx]), u1 = v4_splat(x1[(size_t)l * incx]);
                const v4 b0 = v4_load(al), b1 = v4_load(al + 4);
                s00 = v4_madd(s00, u0, b0); s01 = v4_madd(s01, u0, b1);
                s10 = v4_madd(s10, u1, b0); s11 = v4_madd(s11, u1, b1);
            }
            v4_store(y0 + j, s00); v4_store(y0 + j + 4, s01);
            v4_store(y1 + j, s10); v4_store(y1 + j + 4, s11);
        }
        if (j + 4 <= n) {
            v4 s0 = v4_splat(0.0), s1 = s0;
            for (int l = 0; l < k; l++) {
                const v4 b = v4_load(a + (size_t)l * lda + j);
                s0 = v4_madd(s0, v4_splat(x0[(size_t)l * incx]), b); s1 = v4_madd(s1, v4_splat(x1[(size_t)l * incx]), b);
            }
            v4_store(y0 + j, s0); v4_store(y1 + j, s1);
            j += 4;
        }
        for (; j + 2 <= n; j += 2) {
            v2 s0 = v2_splat(0.0), s1 = s0;
            for (int l = 0; l < k; l++) {
                const v2 b = v2_load(a + (size_t)l * lda + j);
                s0 = v2_madd(s0, v2_splat(x0[(size_t)l * incx]), b); s1 = v2_madd(s1, v2_splat(x1[(size_t)l * incx]), b);
            }
            v2_store(y0 + j, s0); v2_store(y1 + j, s1);
        }
        for (; j < n; j++) {
            double s0 = 0.0, s1 = 0.0;
            for (int l = 0; l < k; l++) {
                const double b = a[(size_t)l * lda + j];
                s0 += x0[(size_t)l * incx] * b; s1 += x1[(size_t)l * incx] * b;
            }
            y0[j] = s0; y1[j] = s1;
        }
    }
    if (i < m) rows_sum(n, k, lda, x + (size_t)i * ldx, incx, a, y + (size_t)i * ldy);
}

/* c = a b, a and c m x n, b n x n: each c_ij = a_i0 b_0j + a_i1 b_1j + ... summed in the order of k (rows_times) */
static void matmul_rows(int m, int n, const double *restrict a, const double *restrict b, double *restrict c)
{
    rows_times(m, n, n, a, n, 1, b, n, c, n);
}

static void transpose(int m, int n, const double *restrict a, double *restrict t)
{   /* t (n x m) = a^T, a m x n */
    for (int i = 0; i < m; i++)
        for (int j = 0; j < n; j++) t[(size_t)j * m + i] = a[(size_t)i * n + j];
}

static void matmul(int n, const double *restrict a, const double *restrict b, double *restrict c)
{   /* c = a b, n x n */
    matmul_rows(n, n, a, b, c);
}

/* O = A P of A = [[0, D], [X, Y]] (n2 = 2 r; D diagonal), P n2 x n2: the top rows D P_bottom, the bottom
 * rows [X, Y] P (the same sums as the full product without its exact zeros) */
static void state_times(int r, const double *restrict A, const double *restrict P, double *restrict O)
{
    const int n2 = 2 * r;
    for (int i = 0; i < r; i++) {
        const double d = A[(size_t)i * n2 + r + i];
        const double *pi = P + (size_t)(r + i) * n2;
        double *oi = O + (size_t)i * n2;
        for (int j = 0; j < n2; j++) oi[j] = d * pi[j];
    }
    matmul_rows(r, n2, A + (size_t)r * n2, P, O + (size_t)r * n2);
}

/* A^2 of A = [[0, D], [X, Y]] (n2 = 2 r; D diagonal, the balanced identity block), by blocks:
 * [[D X, D Y], [Y X, X D + Y Y]]; the same sums as the full product without its exact zeros */
static void square_state(int r, const double *restrict A, double *restrict S)
{
    const int n2 = 2 * r;
    for (int i = 0; i < r; i++) {
        const double d = A[(size_t)i * n2 + r + i];
        for (int j = 0; j < n2; j++) S[(size_t)i * n2 + j] = d * A[(size_t)(r + i) * n2 + j];
    }
    for (int i = r; i < n2; i++) {
        const double *ai = A + (size_t)i * n2;
        double *si = S + (size_t)i * n2;
        for (int j = 0; j < n2; j++) si[j] = 0.0;
        for (int k = 0; k < r; k++)             /* X D: row k of A's top block is d_k e_(r+k) */
            si[r + k] += ai[k] * A[(size_t)k * n2 + r + k];
        for (int k = r; k < n2; k++) {          /* Y [X, Y] */
            const double aik = ai[k];
            const double *ak = A + (size_t)k * n2;
            for (int j = 0; j < n2; j++) si[j] += aik * ak[j];
        }
    }
}

static void matvec(int m, int n, const double *restrict a, const double *restrict x, double *restrict y)
{   /* y = a x, a m x n; four rows per sweep of x: four independent sums (each in the order of j, the same
     * bits), so that the additions of one row do not wait for each other */
    int i = 0;
    for (; i + 4 <= m; i += 4) {
        const double *a0 = a + (size_t)i * n, *a1 = a0 + n, *a2 = a1 + n, *a3 = a2 + n;
        double s0 = 0.0, s1 = 0.0, s2 = 0.0, s3 = 0.0;
        for (int j = 0; j < n; j++) {
            const double xj = x[j];
            s0 += a0[j] * xj; s1 += a1[j] * xj; s2 += a2[j] * xj; s3 += a3[j] * xj;
        }
        y[i] = s0; y[i + 1] = s1; y[i + 2] = s2; y[i + 3] = s3;
    }
    const int rest = m - i;         /* the last 1 to 3 rows in one sweep too */
    if (rest == 3) {
        const double *a0 = a + (size_t)i * n, *a1 = a0 + n, *a2 = a1 + n;
        double s0 = 0.0, s1 = 0.0, s2 = 0.0;
        for (int j = 0; j < n; j++) {
            const double xj = x[j];
            s0 += a0[j] * xj; s1 += a1[j] * xj; s2 += a2[j] * xj;
        }
        y[i] = s0; y[i + 1] = s1; y[i + 2] = s2;
    } else if (rest == 2) {
        const double *a0 = a + (size_t)i * n, *a1 = a0 + n;
        double s0 = 0.0, s1 = 0.0;
        for (int j = 0; j < n; j++) { const double xj = x[j]; s0 += a0[j] * xj; s1 += a1[j] * xj; }
        y[i] = s0; y[i + 1] = s1;
    } else if (rest == 1) {
        const double *a0 = a + (size_t)i * n;
        double s0 = 0.0;
        for (int j = 0; j < n; j++) s0 += a0[j] * x[j];
        y[i] = s0;
    }
}

static void vecmat_add(int m, int n, int lda, const double *restrict x, const double *restrict a,
                       const double *restrict y0, double *restrict y)
{   /* y = x a, a m x n (row stride lda), y (n,): y_j = 0 + ((x_0 a_0j + x_1 a_1j) + (x_2 a_2j + x_3 a_3j)) + ...
     * over groups of four rows, then + x_i a_ij for the last rows; eight (then one) columns of y at a
     * time in registers; y0 (not NULL): y_j = y0_j + that sum instead */
    int j = 0;
    for (; j + 8 <= n; j += 8) {
        const v4 z = v4_splat(0.0);
        v4 s0 = z, s1 = z;
        int i = 0;
        for (; i + 4 <= m; i += 4) {
            const double *a0 = a + (size_t)i * lda + j, *a1 = a0 + lda, *a2 = a1 + lda, *a3 = a2 + lda;
            const v4 x0 = v4_splat(x[i]), x1 = v4_splat(x[i + 1]), x2 = v4_splat(x[i + 2]), x3 = v4_splat(x[i + 3]);
#define LDK_GROUP(c) v4_add(v4_add(v4_mul(x0, v4_load(a0 + (c))), v4_mul(x1, v4_load(a1 + (c)))), \
                             v4_add(v4_mul(x2, v4_load(a2 + (c))), v4_mul(x3, v4_load(a3 + (c)))))
            s0 = v4_add(s0, LDK_GROUP(0)); s1 = v4_add(s1, LDK_GROUP(4));
#undef LDK_GROUP
        }
        for (; i < m; i++) {
            const double *ai = a + (size_t)i * lda + j;
            const v4 xi = v4_splat(x[i]);
            s0 = v4_madd(s0, xi, v4_load(ai)); s1 = v4_madd(s1, xi, v4_load(ai + 4));
        }
        if (y0) { s0 = v4_add(v4_load(y0 + j), s0); s1 = v4_add(v4_load(y0 + j + 4), s1); }
        v4_store(y + j, s0); v4_store(y + j + 4, s1);
    }
    for (; j < n; j++) {
        double s0 = 0.0;
        int i = 0;
        for (; i + 4 <= m; i += 4) {
            const double *a0 = a + (size_t)i * lda + j;
            const double *a2 = a0 + 2 * (size_t)lda;
            s0 += (x[i] * a0[0] + x[i + 1] * a0[lda]) + (x[i + 2] * a2[0] + x[i + 3] * a2[lda]);
        }
        for (; i < m; i++) s0 += x[i] * a[(size_t)i * lda + j];
        y[j] = y0 ? y0[j] + s0 : s0;
    }
}

static void vecmat(int m, int n, int lda, const double *restrict x, const double *restrict a, double *restrict y)
{
    vecmat_add(m, n, lda, x, a, NULL, y);
}

/* y_j -= f x_j for j0 <= j < n: each entry its own multiply and subtract (any grouping of the entries gives the
 * same bits), four, then two, then one at a time */
static inline void row_msub(double *restrict y, double f, const double *restrict x, int j0, int n)
{
    int j = j0;
    const v4 f4 = v4_splat(f);
    for (; j + 4 <= n; j += 4) v4_store(y + j, v4_msub(v4_load(y + j), f4, v4_load(x + j)));
    if (j + 2 <= n) { v2_store(y + j, v2_msub(v2_load(y + j), v2_splat(f), v2_load(x + j))); j += 2; }
    if (j < n) y[j] -= f * x[j];
}

static int lu(int n, double *a, int *piv)
{   /* in place, partial pivoting; 0 if singular or not finite */
    for (int k = 0; k < n; k++) {
        int p = k;
        double best = fabs(a[(size_t)k * n + k]);
        for (int i = k + 1; i < n; i++) {
            double v = fabs(a[(size_t)i * n + k]);
            if (v > best) { best = v; p = i; }
        }
        if (!(best > 0.0) || !isfinite(best)) return 0;
        piv[k] = p;
        if (p != k)
            for (int j = 0; j < n; j++) {
                double t = a[(size_t)k * n + j]; a[(size_t)k * n + j] = a[(size_t)p * n + j]; a[(size_t)p * n + j] = t;
            }
        const double inv = 1.0 / a[(size_t)k * n + k];
        const double *restrict ak = a + (size_t)k * n;
        for (int i = k + 1; i < n; i++) {      /* the rows whose multiplier is not 0 */
            double *restrict ai = a + (size_t)i * n;
            const double f = ai[k] * inv;
            ai[k] = f;
            if (f != 0.0) row_msub(ai, f, ak, k + 1, n);
        }
    }
    return 1;
}

#if defined(__GNUC__)
#define LDK_ALWAYS_INLINE static inline __attribute__((always_inline))
#else
#define LDK_ALWAYS_INLINE static inline
#endif

/* columns j .. j + width - 1 of row i of b (width 8 or 10, a constant where it is inlined: the sums in
 * registers; bij = b + i nrhs + j, bj = b + j): b_ij -= a_ik b_kj for k0 <= k < k1 ascending (k != i), the
 * a_ik that are 0 skipped (lu_solve) */
LDK_ALWAYS_INLINE void solve_block(const int width, int k0, int k1, const double *restrict ai,
                                   const double *restrict bj, int nrhs, double *restrict bij)
{   /* the first 8 columns as two v4, the last two of ten as a v2 */
    v4 s0 = v4_load(bij), s1 = v4_load(bij + 4);
    v2 s2 = width == 10 ? v2_load(bij + 8) : v2_splat(0.0);
    for (int k = k0; k < k1; k++) {
        const double f = ai[k];
        if (f != 0.0) {
            const double *bk = bj + (size_t)k * nrhs;
            const v4 fv = v4_splat(f);
            s0 = v4_msub(s0, fv, v4_load(bk)); s1 = v4_msub(s1, fv, v4_load(bk + 4));
            if (width == 10) s2 = v2_msub(s2, v2_splat(f), v2_load(bk + 8));
        }
    }
    v4_store(bij, s0); v4_store(bij + 4, s1);
    if (width == 10) v2_store(bij + 8, s2);
}

static void lu_solve(int n, const double *a, const int *piv, double *b, int nrhs)
{   /* b (n, nrhs) overwritten by a^-1 b */
    if (nrhs == 1) {      /* the same operations in the same order, without the loop over the columns */
        for (int k = 0; k < n; k++) {
            const int p = piv[k];
            if (p != k) { const double t = b[k]; b[k] = b[p]; b[p] = t; }
        }
        for (int i = 1; i < n; i++) {
            const double *ai = a + (size_t)i * n;
            double bi = b[i];
            for (int k = 0; k < i; k++) bi -= ai[k] * b[k];
            b[i] = bi;
        }
        for (int i = n - 1; i >= 0; i--) {
            const double *ai = a + (size_t)i * n;
            double bi = b[i];
            for (int k = i + 1; k < n; k++) bi -= ai[k] * b[k];
            b[i] = bi * (1.0 / ai[i]);
        }
        return;
    }
    for (int k = 0; k < n; k++) {
        int p = piv[k];
        if (p != k)
            for (int j = 0; j < nrhs; j++) {
                double t = b[(size_t)k * nrhs + j]; b[(size_t)k * nrhs + j] = b[(size_t)p * nrhs + j]; b[(size_t)p * nrhs + j] = t;
            }
    }
    /* forward (rows i ascending: b_i -= a_ik b_k, k < i ascending), then back (rows i descending: b_i -=
     * a_ik b_k, k > i ascending, then times 1 / a_ii); eight (then two, one) columns at a time in registers: each entry's operations in
     * the same order as one column at a time */
    for (int pass = 0; pass < 2; pass++)
        for (int step = 0; step < n; step++) {
            const int i = pass ? n - 1 - step : step;
            const int k0 = pass ? i + 1 : 0, k1 = pass ? n : i;
            const double *ai = a + (size_t)i * n;
            double *bi = b + (size_t)i * nrhs;
            int j = 0;
            for (; j + 8 <= nrhs; j += 8) {
                if (nrhs - j == 10) {       /* the last ten at once (18, 10 columns: no block of two) */
                    solve_block(10, k0, k1, ai, b + j, nrhs, bi + j);
                    j += 2;
                    continue;
                }
                solve_block(8, k0, k1, ai, b + j, nrhs, bi + j);
            }
            for (; j + 2 <= nrhs; j += 2) {
                v2 s0 = v2_load(bi + j);
                for (int k = k0; k < k1; k++) {
                    const double f = ai[k];
                    if (f != 0.0) s0 = v2_msub(s0, v2_splat(f), v2_load(b + (size_t)k * nrhs + j));
                }
                v2_store(bi + j, s0);
            }
            for (; j < nrhs; j++) {
                double s0 = bi[j];
                for (int k = k0; k < k1; k++) { const double f = ai[k]; if (f != 0.0) s0 -= f * b[(size_t)k * nrhs + j]; }
                bi[j] = s0;
            }
            if (pass) {
                const double inv = 1.0 / ai[i];
                for (j = 0; j < nrhs; j++) bi[j] *= inv;
            }
        }
}

static double py_mod(double x, double m)
{   /* Python's float x % m for m > 0 */
    double r = fmod(x, m);
    if (r != 0.0) { if (r < 0.0) r += m; }
    else r = 0.0;
    return r;
}

/* ------------------------------------------------------------------ kinematics (FourBarGeometry._state_scalar) */
typedef struct { double phi3, phi4, w3, w4, a3, a4, ax, ay, aAx, aAy, aBx, aBy; } kin_t;

static int kinematics(const ldk_model *m, double th, double w, double al, kin_t *k)
{
    const double a = m->crank, b = m->coupler, c = m->rocker, d = m->frame;
    const double ct = cos(th), st = sin(th);
    const double ax = a * ct, ay = a * st;
    const double dx = d - ax, dy = -ay;
    const double f2 = dx * dx + dy * dy;
    const double f = sqrt(f2);
    const double cos_beta = (b * b + f2 - c * c) / (2.0 * b * f);
    if (!(fabs(cos_beta) <= 1.0 + 1e-12)) return 0;
    double phi3 = atan2(dy, dx) + acos(fmax(-1.0, fmin(1.0, cos_beta)));
    const double c3 = cos(phi3), s3 = sin(phi3);
    const double bx = ax + b * c3, by = ay + b * s3;
    const double phi4 = atan2(by, bx - d);
    phi3 = atan2(s3, c3);
    const double c4 = cos(phi4), s4 = sin(phi4);
    const double s34 = sin(phi4 - phi3), c34 = cos(phi4 - phi3);
    const double w3 = -a * w * sin(phi4 - th) / (b * s34);
    const double w4 = -a * w * sin(phi3 - th) / (c * s34);
    k->a3 = (a * w * w * cos(th - phi4) - a * al * sin(phi4 - th) + b * w3 * w3 * c34 - c * w4 * w4) / (b * s34);
    k->a4 = (a * al * sin(phi3 - th) - a * w * w * cos(th - phi3) - b * w3 * w3 + c * w4 * w4 * c34) / (-c * s34);
    k->phi3 = phi3; k->phi4 = phi4; k->w3 = w3; k->w4 = w4; k->ax = ax; k->ay = ay;
    k->aAx = a * (-al * st - w * w * ct); k->aAy = a * (al * ct - w * w * st);
    k->aBx = c * (-k->a4 * s4 - w4 * w4 * c4); k->aBy = c * (k->a4 * c4 - w4 * w4 * s4);
    return 1;
}

/* ------------------------------------------------------------------ geometry (ReducedFourBarModel._geometry_at) */
typedef struct {
    kin_t kin;
    double a[18];         /* (1, c3, s3) x (1, c3, s3), (1, c4, s4) x (1, c4, s4) with a_c = a[0:3], a_r = a[9:12] */
    double omega;
    double k_c[4], k_r[4];
    double *M, *K, *C_lin, *p, *S, *axial;   /* M, C_lin, S in the angle cache */
    const double *St;     /* S^T (r x ns), in the angle cache */
    const double *Ge;     /* (2 N, np): the turning elements' G_e of the angle (g_turns), in the angle cache */
    double *Mlu;          /* M's LU factors and pivots in the angle cache */
    double *Mch;          /* M's Cholesky factor in the angle cache */
    double *scratch;      /* for the angle cache's contractions and the packed sums */
    double *slot;         /* the angle's slot in the cache */
} geo_t;

static double omega_at(const ldk_model *m, double theta)
{
    if (!m->omega_grid) return m->omega_value;
    const int G = m->omega_grid;
    const double x = py_mod(theta, 2.0 * LDK_PI) * (G / (2.0 * LDK_PI));
    int i = (int)x;
    if (i > G - 1) i = G - 1;
    const double f = x - i;
    return (1.0 - f) * m->omega_nodes[i] + f * m->omega_nodes[(i + 1) % G];
}

/* The angle cache (m->keep, shared by the model's views): what a crank state's matrices take from the
 * crank angle alone -- a = (1, c3, s3) x (1, c3, s3), (1, c4, s4) x (1, c4, s4), omega, M, C_lin, the
 * packed K_e, the elements' G_e, the interpolant's axial forces per unit (omega^2, alpha) and S -- for the
 * last ANGLE_SLOTS angles (keyed by the bits of theta, the least recently used replaced). These are the
 * expensive contractions; the parts of the crank speed and acceleration (kinematics, p, K, the axial
 * forces) are formed per call. A step takes its midpoint and its end, its step-mean torque those and its
 * start (the previous step's end), its outputs its end: two angles per step computed, the same numbers
 * as computing each again (a pure function of theta). Layout: keep[0] a use counter, then the slots:
 * [theta, last use, a (18), omega, M's LU state (NaN: not yet, 1: done, 0: singular), its Cholesky factor's
 * state (likewise), 1 spare, M (r r), C_lin (r r), K_e (np), G_e (2 N np), hA (4 N), S (ns r), S^T (r ns), the
 * LU factors of M (r r) and their pivots (r ints in r doubles' room), M's Cholesky factor (r r)]; M's LU and
 * Cholesky factors are computed when first needed. */
#define ANGLE_SLOTS 3
#define SLOT_HEAD 24

static size_t slot_size(int r, int n_el, int ng)
{
    const size_t rr = (size_t)r * r, np = (size_t)r * (r + 1) / 2, ns = (size_t)n_el * (1 + ng);
    (void)ng;
    return SLOT_HEAD + 2 * rr + np + 2 * (size_t)n_el * np + 4 * (size_t)n_el + 2 * ns * r + rr + r + rr;
}

size_t ldk_keep_size(int r, int n_el, int ng)
{
    return 1 + ANGLE_SLOTS * slot_size(r, n_el, ng);
}

/* the quantities of the crank angle theta (kinematics k of that angle) into the slot s; scratch: 3 np + 2K + 1 */
static void angle_fill(const ldk_model *m, double theta, const kin_t *k, double *s, double *scratch)
{
    const int r = m->r, rr = r * r, N = m->n_el, ns = N * (1 + m->ng), np = m->np;
    const int *tu = m->tri, *tl = m->tri + np;
    const double c3 = cos(k->phi3), s3 = sin(k->phi3), c4 = cos(k->phi4), s4 = sin(k->phi4);
    const double a[18] = {1.0, c3, s3, c3, c3 * c3, c3 * s3, s3, s3 * c3, s3 * s3,
                          1.0, c4, s4, c4, c4 * c4, c4 * s4, s4, s4 * c4, s4 * s4};
    memcpy(s + 2, a, sizeof a);
    double *M = s + SLOT_HEAD, *C_lin = M + rr, *Ke = C_lin + rr, *Ge = Ke + np, *hA = Ge + 2 * (size_t)N * np;
    double *S = hA + 4 * N;
    /* mkc = mkc0 + products @ T_mkc -> M, K_e, C_lin omega; symmetric: the upper triangles, mirrored */
    const double pr[10] = {c3, s3, c3 * c3, c3 * s3, s3 * s3, c4, s4, c4 * c4, c4 * s4, s4 * s4};
    double *mkc = scratch;
    vecmat_add(10, 3 * np, 3 * np, pr, m->T_mkc, m->mkc0, mkc);     /* mkc0 + the products' sum */
    const double omega = s[20] = omega_at(m, theta);
    const double inv_omega = 1.0 / omega;
    for (int t = 0; t < np; t++) {
        const int u = tu[t], l = tl[t];
        M[u] = M[l] = mkc[t];
        C_lin[u] = C_lin[l] = mkc[2 * np + t] * inv_omega;
        Ke[t] = mkc[np + t];
    }
    if (m->stiffness == 1) {   /* the axial forces' trigonometric interpolant at theta; G_e = aa @ TG_e */
        const int H = m->harmonics, nh = 2 * H + 1;
        double *h = mkc + 3 * np;
        h[0] = 1.0;
        /* cos(i theta), sin(i theta) by rotations by theta (the angle-addition recurrence): a rounding error of
         * about 2 i ulp, against cos and sin of the rounded product i theta (an error of |i theta| ulp in the
         * argument: more than the recurrence's once |theta| > 2) and a libm call each */
        if (H >= 1) {
            const double c1 = cos(theta), s1 = sin(theta);
            h[1] = c1; h[H + 1] = s1;
            for (int i = 2; i <= H; i++) {
                const double c = h[i - 1], sn = h[H + i - 1];
                h[i] = c * c1 - sn * s1;
                h[H + i] = sn * c1 + c * s1;
            }
        }
        vecmat(nh, 4 * N, 4 * N, h, m->axial_f, hA);
        for (int e = 0; e < 2 * N; e++)       /* the others' G_e is their 00 row (geometry reads it there) */
            if (m->g_turns[e]) vecmat(9, np, np, a + (e < N ? 0 : 9), m->TG + (size_t)e * 9 * np, Ge + (size_t)e * np);
    }
    /* S = a_r @ SP, and S^T of SP^T's blocks (the same numbers) */
    const size_t nsr = (size_t)ns * r;
    for (size_t i = 0; i < nsr; i++) S[i] = m->SP[i] + c4 * m->SP[nsr + i] + s4 * m->SP[2 * nsr + i];
    if (m->SPt) {
        double *St = S + nsr;
        for (size_t i = 0; i < nsr; i++) St[i] = m->SPt[i] + c4 * m->SPt[nsr + i] + s4 * m->SPt[2 * nsr + i];
    } else transpose(ns, r, S, S + nsr);
}

/* the slot of theta (computed into the least recently used one if absent) */
static const double *angle_slot(const ldk_model *m, double theta, const kin_t *k, double *scratch)
{
    double *keep = m->keep;
    const size_t size = slot_size(m->r, m->n_el, m->ng);
    double *oldest = NULL;
    if (!(keep[0] >= 0.0)) keep[0] = 0.0;     /* a cleared cache (all NaN) */
    for (int i = 0; i < ANGLE_SLOTS; i++) {
        double *s = keep + 1 + i * size;
        if (memcmp(s, &theta, sizeof theta) == 0) { s[1] = ++keep[0]; return s; }
        /* an empty slot (last use NaN) first, else the least recently used */
        if (!oldest || isnan(s[1]) || (!isnan(oldest[1]) && s[1] < oldest[1])) oldest = s;
    }
    oldest[0] = NAN;          /* invalid while it is filled */
    oldest[21] = NAN;         /* M's LU: not yet */
    oldest[22] = NAN;         /* M's Cholesky factor: not yet */
    angle_fill(m, theta, k, oldest, scratch);
    oldest[0] = theta;
    oldest[1] = ++keep[0];
    return oldest;
}

/* the crank state's matrices: those of the angle from its slot (M, C_lin, G_e, S point there), p, K and the
 * axial forces of (theta, w, al) into the workspace */
static int geometry(const ldk_model *m, double theta, double w, double al, geo_t *g)
{
    const int r = m->r, N = m->n_el, np = m->np;
    const int *tu = m->tri, *tl = m->tri + np;
    if (!kinematics(m, theta, w, al, &g->kin)) return 0;
    const kin_t *k = &g->kin;
    const double *s = angle_slot(m, theta, k, g->scratch);
    memcpy(g->a, s + 2, sizeof g->a);
    g->omega = s[20];
    const size_t rr = (size_t)r * r, ns = (size_t)N * (1 + m->ng);
    const double *Ke = s + SLOT_HEAD + 2 * rr, *Ge = Ke + np, *hA = Ge + 2 * (size_t)N * np;
    g->M = (double *)(s + SLOT_HEAD);
    g->C_lin = g->M + rr;
    g->Ge = Ge;
    g->S = (double *)(hA + 4 * N);
    g->St = g->S + ns * r;
    g->Mlu = g->S + 2 * ns * r;
    g->Mch = g->Mlu + rr + r;
    g->slot = (double *)s;
    const double c3 = g->a[1], s3 = g->a[2], c4 = g->a[10], s4 = g->a[11];
    g->k_c[0] = k->aAx * c3 + k->aAy * s3;
    g->k_c[1] = -k->aAx * s3 + k->aAy * c3;
    g->k_c[2] = -(k->w3 * k->w3);
    g->k_c[3] = k->a3;
    g->k_r[0] = 0.0; g->k_r[1] = 0.0; g->k_r[2] = -(k->w4 * k->w4); g->k_r[3] = k->a4;
    double pv[26];
    const double ac[3] = {1.0, c3, s3}, ar[3] = {1.0, c4, s4};
    for (int x = 0; x < 3; x++)
        for (int y = 0; y < 4; y++) { pv[4 * x + y] = ac[x] * g->k_c[y]; pv[12 + 4 * x + y] = ar[x] * g->k_r[y]; }
    pv[24] = k->aBx; pv[25] = k->aBy;
    vecmat(26, r, r, pv, m->Tp, g->p);
    if (m->stiffness == 1) {   /* K = K_e + sum_e N_e G_e (the sum in the order of the elements; G_e of an
                                * element that does not turn: its 00 row of TG, the full sum's value, whose
                                * zero terms add nothing) */
        for (int i = 0; i < 2 * N; i++) g->axial[i] = hA[i] * (w * w) + hA[2 * N + i] * al;
        double *acc = g->scratch;
        const double *ge[2 * N];
        for (int e = 0; e < 2 * N; e++) ge[e] = m->g_turns[e] ? Ge + (size_t)e * np : m->TG + (size_t)e * 9 * np;
        int t = 0;          /* acc_t = 0 + N_0 G_0,t + N_1 G_1,t + ..., eight (then one) entries in registers */
        for (; t + 8 <= np; t += 8) {
            const v4 z = v4_splat(0.0);
            v4 s0 = z, s1 = z;
            for (int e = 0; e < 2 * N; e++) {
                const v4 ne = v4_splat(g->axial[e]);
                const double *gt = ge[e] + t;
                s0 = v4_madd(s0, ne, v4_load(gt)); s1 = v4_madd(s1, ne, v4_load(gt + 4));
            }
            v4_store(acc + t, s0); v4_store(acc + t + 4, s1);
        }
        for (; t < np; t++) {
            double s0 = 0.0;
            for (int e = 0; e < 2 * N; e++) s0 += g->axial[e] * ge[e][t];
            acc[t] = s0;
        }
        for (t = 0; t < np; t++) g->K[tu[t]] = g->K[tl[t]] = Ke[t] + acc[t];
    } else {
        for (int t = 0; t < np; t++) g->K[tu[t]] = g->K[tl[t]] = Ke[t];
        for (int i = 0; i < 2 * N; i++) g->axial[i] = 0.0;
    }
    return 1;
}

/* a use of the geometry's angle slot (a geometry kept by the caller, not looked up again: the cache's
 * least recently used slot stays the one the lookups would leave) */
static void touch(const ldk_model *m, const geo_t *g)
{
    g->slot[1] = ++m->keep[0];
}

/* the LU factors of M at the geometry's crank angle (lu with partial pivoting, kept in its slot:
 * computed once per angle) into *a, *piv; 0 if M is singular */
static int m_lu(const ldk_model *m, const geo_t *g, const double **a, const int **piv)
{
    const int r = m->r;
    double *s = g->slot;
    double *f = g->Mlu;
    int *pv = (int *)(f + (size_t)r * r);
    if (isnan(s[21])) {
        memcpy(f, g->M, sizeof(double) * r * r);
        s[21] = lu(r, f, pv) ? 1.0 : 0.0;
    }
    *a = f; *piv = pv;
    return s[21] == 1.0;
}

/* the Cholesky factor U of the symmetric a = U^T U (n x n, in place: U in the upper triangle, by rows: row j's
 * a_jk (k >= j) less u_ij u_ik for the rows i < j above in ascending order (those with u_ij not 0), then u_jj =
 * sqrt(a_jj), u_jk = a_jk / u_jj; the lower triangle is left as it was); 0 if a is not positive definite (or not
 * finite). Each entry's operations those of the right-looking form (row j scaled, then subtracted from the rows
 * below), in the same order; here a row's sums stay in registers, eight, four, two, one columns at a time. Half
 * the operations of lu, for the mass and stiffness matrices (symmetric positive definite) */
static int chol(int n, double *a)
{
    for (int j = 0; j < n; j++) {
        double *restrict aj = a + (size_t)j * n;
        int k = j;
        for (; k + 8 <= n; k += 8) {
            v4 s0 = v4_load(aj + k), s1 = v4_load(aj + k + 4);
            for (int i = 0; i < j; i++) {
                const double *ui = a + (size_t)i * n;
                const double f = ui[j];
                if (f != 0.0) {
                    const v4 fv = v4_splat(f);
                    s0 = v4_msub(s0, fv, v4_load(ui + k)); s1 = v4_msub(s1, fv, v4_load(ui + k + 4));
                }
            }
            v4_store(aj + k, s0); v4_store(aj + k + 4, s1);
        }
        if (k + 4 <= n) {
            v4 s0 = v4_load(aj + k);
            for (int i = 0; i < j; i++) {
                const double *ui = a + (size_t)i * n;
                const double f = ui[j];
                if (f != 0.0) s0 = v4_msub(s0, v4_splat(f), v4_load(ui + k));
            }
            v4_store(aj + k, s0);
            k += 4;
        }
        if (k + 2 <= n) {
            v2 s0 = v2_load(aj + k);
            for (int i = 0; i < j; i++) {
                const double *ui = a + (size_t)i * n;
                const double f = ui[j];
                if (f != 0.0) s0 = v2_msub(s0, v2_splat(f), v2_load(ui + k));
            }
            v2_store(aj + k, s0);
            k += 2;
        }
        if (k < n) {
            double s0 = aj[k];
            for (int i = 0; i < j; i++) {
                const double f = a[(size_t)i * n + j];
                if (f != 0.0) s0 -= f * a[(size_t)i * n + k];
            }
            aj[k] = s0;
        }
        const double djj = aj[j];
        if (!(djj > 0.0) || !isfinite(djj)) return 0;
        const double ujj = sqrt(djj), inv = 1.0 / ujj;
        aj[j] = ujj;
        for (k = j + 1; k < n; k++) aj[k] *= inv;
    }
    return 1;
}

/* b (n,) overwritten by a^-1 b, a = U^T U of chol: U^T y = b (y_i = b_i / u_ii, then b_k -= u_ik y_i for k > i),
 * then U x = y (rows descending) */
static void chol_solve(int n, const double *u, double *b)
{
    for (int i = 0; i < n; i++) {
        const double *ui = u + (size_t)i * n;
        const double y = b[i] / ui[i];
        b[i] = y;
        row_msub(b, y, ui, i + 1, n);       /* b_k -= y u_ik: the product's factors commute */
    }
    for (int i = n - 1; i >= 0; i--) {
        const double *ui = u + (size_t)i * n;
        double x = b[i];
        for (int k = i + 1; k < n; k++) x -= ui[k] * b[k];
        b[i] = x / ui[i];
    }
}

/* M's Cholesky factor at the geometry's crank angle (chol, kept in its slot: computed once per angle) into
 * *l; 0 if M is not positive definite */
static int m_chol(const ldk_model *m, const geo_t *g, const double **l)
{
    const int r = m->r;
    double *s = g->slot;
    if (isnan(s[22])) {
        memcpy(g->Mch, g->M, sizeof(double) * r * r);
        s[22] = chol(r, g->Mch) ? 1.0 : 0.0;
    }
    *l = g->Mch;
    return s[22] == 1.0;
}

/* d of the rocker's damping S^T diag(d) S / omega (ReducedFourBarModel._damping_diagonal) of the state
 * (q, q') into x[2 ns ..]: x (4 ns) holds S q, S q' / omega, d and room; 0 if the loss factor is not > 0 (or
 * not finite) somewhere */
static int damping_diagonal(const ldk_model *m, const geo_t *g, const double *q, const double *qd, double *x)
{
    const int r = m->r, N = m->n_el, ng = m->ng, ns = N * (1 + ng);
    double *v = x + ns, *d = v + ns;
    const double *wa = m->cw, *wb = m->cw + ng;
    if (m->reading == 0) {                      /* S q, S q' / omega */
        rows_sum2(ns, r, ns, q, qd, g->St, x, v);
        for (int i = 0; i < ns; i++) v[i] /= g->omega;
    } else rows_sum(ns, r, ns, q, 1, g->St, x);     /* S q */
    for (int e = 0; e < N; e++) {
        double de = 0.0;
        /* the amplitudes sqrt(x^2 + v^2) (as reduced.py: hypot's value to an ulp, without its scaling, which
         * strains never need) */
        const double ae = m->reading == 1 ? fabs(x[e]) : sqrt(x[e] * x[e] + v[e] * v[e]);   /* the element's axial part */
        for (int j = 0; j < ng; j++) {
            const int i = N + e * ng + j;
            const double amp = ae + m->half_h * (m->reading == 1 ? fabs(x[i]) : sqrt(x[i] * x[i] + v[i] * v[i]));
            double gv;
            if (m->law == 1) gv = (m->law_c[0] * amp + m->law_c[1]) * amp + m->law_c[2];
            else gv = m->law_c[0] * exp(m->law_c[1] * amp);
            if (!(gv > 0.0) || !isfinite(gv) || !isfinite(amp)) return 0;
            de += gv * wa[j];
            d[i] = gv * wb[j];
        }
        d[e] = de;
    }
    return 1;
}

/* out (n x n) = Y^T diag(d) Y, Y (k, n) of row stride ldy: out_ij = sum over the rows of (Y_ri d_r) Y_rj in
 * their order from 0.0 (row i of out: rows_sum of the weights Y_ri d_r; u: room for k of them) */
static void gram(int k, int n, int ldy, const double *restrict Y, const double *restrict d, double *restrict out,
                 double *restrict u)
{
    for (int i = 0; i < n; i++) {
        for (int row = 0; row < k; row++) u[row] = Y[(size_t)row * ldy + i] * d[row];
        rows_sum(n, k, ldy, u, 1, Y, out + (size_t)i * n);
    }
}

/* C_r(q, q') of Eq. (11) into C: C_lin + S^T diag(d) S / omega; 0 if the loss factor is not > 0 (or not
 * finite) somewhere */
static int damping(const ldk_model *m, const geo_t *g, const double *q, const double *qd, double *C, double *x)
{
    const int r = m->r, rr = r * r, N = m->n_el, ns = N * (1 + m->ng);
    if (!m->law) { memcpy(C, g->C_lin, sizeof(double) * rr); return 1; }
    if (!damping_diagonal(m, g, q, qd, x)) return 0;
    double *sds = g->scratch;
    gram(ns, r, r, g->S, x + 2 * ns, sds, x + 3 * ns);
    const double inv_omega = 1.0 / g->omega;
    for (int t = 0; t < rr; t++) C[t] = g->C_lin[t] + sds[t] * inv_omega;
    return 1;
}

/* C v into cv (r,) of the damping C = C_lin + S^T diag(d) S / omega with d = x[2 ns ..] of damping_diagonal:
 * C_lin v + S^T (d S v) / omega (x[3 ns ..] room) */
static void damping_apply(const ldk_model *m, const geo_t *g, const double *v, double *cv, double *x)
{
    const int r = m->r, ns = m->n_el * (1 + m->ng);
    rows_sum(r, r, r, v, 1, g->C_lin, cv);      /* C_lin v (C_lin symmetric) */
    if (!m->law) return;
    double *y = x + 3 * ns, *sy = g->scratch;
    const double *d = x + 2 * ns;
    rows_sum(ns, r, ns, v, 1, g->St, y);
    for (int i = 0; i < ns; i++) y[i] = d[i] * y[i];
    vecmat(ns, r, r, y, g->S, sy);
    const double inv_omega = 1.0 / g->omega;
    for (int i = 0; i < r; i++) cv[i] += sy[i] * inv_omega;
}

/* C_r(q, q') q' of Eq. (11) into cqd (r,): C_lin q' + S^T (d S q') / omega; 0 as damping */
static int damping_force(const ldk_model *m, const geo_t *g, const double *q, const double *qd, double *cqd,
                         double *x)
{
    if (m->law && !damping_diagonal(m, g, q, qd, x)) return 0;
    damping_apply(m, g, qd, cqd, x);
    return 1;
}

/* ------------------------------------------------------------------ workspace layout */
typedef struct {
    double *M, *K, *C_lin, *p, *S, *axial, *scratch;   /* geometry */
    double *C, *Mlu, *F, *base, *rate, *tmp, *z, *z_prev, *z_est, *x;
    double *A, *pw, *E, *P, *D, *Phi;   /* exponential: A (n2^2), powers (kc n2^2), E, P, D = LU of E - O, Phi (jmax n2^2) */
    double *Pt, *Phit;                  /* P^T and Phi_L^T (gamma_apply's products with them: rows_sum) */
    /* condensation: G, h of the step's end and of its midpoint, M_c, K_c, C_c (nd x nd), W (r x nd), p_c,
     * the LU of K_ff and its right-hand sides (nc x (nd + 1)), the slow state y0, y */
    double *G_end, *h_end, *G_mid, *h_mid, *Mc, *Kc, *Cc, *W, *pc, *Kff, *rhs, *y0, *y;
    double *ST, *Clc;                   /* condensation: S T (ns x nd), T^T C_lin T (nd x nd) of the midpoint */
    double *acc;                        /* (r,) row sums */
    double *u;                          /* (2 r,) gamma_apply's products */
    double *K2, *p2, *axial2;           /* a second crank state's K, p, axial forces (ldk_advance: the step's end) */
    /* the exponential's reuse (kept_exponential; PhiF and Fbr transposed: gamma_kept's products by rows_sum): the
     * F_k that PhiF, Fbl and Fbr were computed from and [valid,
     * dt, n2]; e^(F_k dt) (n2 x n2); the LU factors of F_k's bottom-left block (r x r), its bottom-right block;
     * F - F_k's bottom rows (r x n2), the pass's 2 (y_est - y0) (n2) and the defect's products (r), and a
     * vector (n2) for gamma_kept */
    double *ex_F, *ex_meta, *PhiF, *Fbl, *Fbr, *dF, *de, *dFe, *gv;
    int *piv_m, *piv_d, *piv_f, *piv_b;
} ws_t;

#define JMAX 60

/* the room of w->F: the state matrix (n2 x n2) or the outputs' features (outputs_of: 3 r (3 + N) + 4), the
 * larger (for small bases the features are the larger: r <= 5 at N = 4) */
static size_t f_room(int r, int n_el)
{
    const size_t nn = 4 * (size_t)r * r, nf = 3 * (size_t)r * (3 + n_el) + 4;
    return nn > nf ? nn : nf;
}

size_t ldk_workspace(int r, int n_el, int ng, int harmonics, int kc)
{
    const size_t rr = (size_t)r * r, n2 = 2 * (size_t)r, nn = n2 * n2, ns = (size_t)n_el * (1 + ng);
    size_t geo = 3 * rr + r + ns * r + 2 * n_el + (size_t)n_el * ng * rr
                 + 3 * rr + (2 * harmonics + 1) + 4 * n_el + 2 * rr;
    size_t step = 4 * rr + 2 * rr + f_room(r, n_el) + 3 * n2 + 4 * n2 + 3 * ns + rr + 64
                  + nn + kc * nn + 3 * nn + 16 * nn     /* Phi: 16 squarings kept in place; more: recomputed */
                  + 2 * nn                              /* Pt, Phit */
                  + 8 * rr + 9 * (size_t)r + 64;         /* condensation */
    size_t extra = r + rr + r + 2 * (size_t)n_el + 8      /* acc, K2, p2, axial2 */
                   + ns * r + rr + 2 * ns                 /* ST, Clc, x's fourth and fifth parts */
                   + nn + 8 + nn + 2 * rr + nn / 2 + 3 * n2 + r;   /* ex_F, ex_meta, PhiF, Fbl, Fbr, dF, de, dFe,
                                                                     * gv, piv_b */
    return geo + step + extra + 2 * (size_t)n2 + 64;          /* pivots as doubles */
}

static void layout(const ldk_model *m, ws_t *w, geo_t *g)
{
    const int r = m->r, N = m->n_el, ng = m->ng, H = m->harmonics, kc = m->kc;
    const size_t rr = (size_t)r * r, n2 = 2 * (size_t)r, nn = n2 * n2, ns = (size_t)N * (1 + ng);
    double *p = m->work;
    g->M = p; p += rr; g->K = p; p += rr; g->C_lin = p; p += rr; g->p = p; p += r;
    g->S = p; p += ns * r; g->St = NULL; g->axial = p; p += 2 * N;
    g->Ge = NULL; g->Mlu = NULL; g->Mch = NULL; g->scratch = p; p += (size_t)N * ng * rr; p += 3 * rr + (2 * H + 1) + 4 * N + 2 * rr;   /* geometry scratch */
    w->C = p; p += rr; p += 2 * rr; w->Mlu = p; p += rr;
    p += 2 * rr;
    w->F = p; p += f_room(r, N); w->base = p; p += n2; w->rate = p; p += n2; w->tmp = p; p += n2;
    w->z = p; p += n2; w->z_prev = p; p += n2; w->z_est = p; p += n2; w->u = p; p += n2;
    w->x = p; p += 5 * ns + rr + 64;
    w->A = p; p += nn; w->pw = p; p += kc * nn; w->E = p; p += nn; w->P = p; p += nn; w->D = p; p += nn;
    w->Phi = p; p += 16 * nn; w->Pt = p; p += nn; w->Phit = p; p += nn;
    w->G_end = p; p += rr; w->h_end = p; p += r; w->G_mid = p; p += rr; w->h_mid = p; p += r;
    w->Mc = p; p += rr; w->Kc = p; p += rr; w->Cc = p; p += rr; w->W = p; p += rr; w->pc = p; p += r;
    w->Kff = p; p += rr; w->rhs = p; p += rr + r; w->y0 = p; p += 2 * (size_t)r; w->y = p; p += 2 * (size_t)r;
    w->ST = p; p += ns * r; w->Clc = p; p += rr;
    w->acc = p; p += r; w->K2 = p; p += rr; w->p2 = p; p += r; w->axial2 = p; p += 2 * (size_t)N + 8;
    w->ex_F = p; p += nn; w->ex_meta = p; p += 8; w->PhiF = p; p += nn; w->Fbl = p; p += rr; w->Fbr = p; p += rr;
    w->dF = p; p += nn / 2; w->de = p; p += n2; w->dFe = p; p += n2; w->gv = p; p += n2; w->piv_b = (int *)p; p += r;
    w->piv_m = (int *)p; p += n2; w->piv_d = (int *)p; p += n2 / 2; w->piv_f = (int *)p;
}

/* ------------------------------------------------------------------ exponential (ReducedIntegrator._gamma) */
typedef struct { int j, nphi; double hs; } expo_t;

/* Gamma v = (I + Phi_(j-1)) ... (I + Phi_0) Gamma_h v with Phi_k = Phi_h^(2^k): the last REPEATED levels
 * apply Phi_L (L = phi_levels(j), formed by squarings) 2^(k - L) times instead of forming Phi_k by more
 * squarings (a matrix product each, against a few matrix-vector products per pass) */
#define REPEATED 2
static int phi_levels(int j)
{
    return j > REPEATED ? j - 1 - REPEATED : 0;
}

/* w->F (n2 x n2, n2 = 2 r for the r dynamic coordinates) of (M, C, K) (M by its LU factors Mlu, piv: the
 * bottom block row -M^-1 [K, C] solved, ReducedIntegrator._state_matrix) */
static void state_matrix(ws_t *w, int r, const double *Mlu, const int *piv, const double *K, const double *C)
{
    const int n2 = 2 * r;
    const size_t nn = (size_t)n2 * n2;
    double *F = w->F, *kcs = w->P;      /* [K, C] (r x n2), then M^-1 [K, C] (P is formed later) */
    for (int i = 0; i < r; i++)
        for (int jj = 0; jj < r; jj++) { kcs[i * n2 + jj] = K[i * r + jj]; kcs[i * n2 + r + jj] = C[i * r + jj]; }
    lu_solve(r, Mlu, piv, kcs, n2);
    for (size_t i = 0; i < nn / 2; i++) F[i] = 0.0;
    for (int i = 0; i < r; i++) F[(size_t)i * n2 + r + i] = 1.0;
    for (size_t i = 0; i < nn / 2; i++) F[nn / 2 + i] = -kcs[i];
}

/* the Pade approximant of the balanced, scaled F dt (F: n2 x n2, not changed): D = LU of (E - O), P,
 * Phi_0 .. Phi_L by squarings, L = phi_levels(j) (j > 16 fails); apply: also P^T and Phi_L^T (w->Pt, w->Phit), which
 * gamma_apply takes (a kept exponential's kept_factors and gamma_kept do not) */
static int exponential_of(const ldk_model *m, ws_t *w, int r, const double *F, double dt, int apply, expo_t *ex)
{
    const int n2 = 2 * r, kc = m->kc;
    const size_t nn = (size_t)n2 * n2;
    const double *s = m->scale;
    double norm = 0.0;
    double *A = w->A;
    for (int i = 0; i < n2; i++) {
        double row = 0.0;
        for (int jj = 0; jj < n2; jj++) {
            const double v = (F[(size_t)i * n2 + jj] * (s[jj] / s[i])) * dt;
            A[(size_t)i * n2 + jj] = v;
            row += fabs(v);
        }
        if (!(row <= norm)) norm = row;     /* NaN propagates */
    }
    norm += dt;
    if (!isfinite(norm)) return 0;
    int j;
    frexp(norm, &j);
    if (j < 0) j = 0;
    if (j > 16) return 0;
    if (j) {      /* ldexp(A, -j): the product with the power of two, rounded once as ldexp's */
        const double f = ldexp(1.0, -j);
        for (size_t i = 0; i < nn; i++) A[i] = A[i] * f;
    }
    ex->j = j;
    ex->hs = ldexp(dt, -j);
    /* powers (I), A^2, A^4, ... (pw + k nn: the k-th; the identity's term is 0 + c_0 I) */
    double *pw = w->pw;
    if (kc > 1) square_state(r, A, pw + nn);
    for (int k = 2; k < kc; k++) matmul(n2, pw + (k - 1) * nn, pw + nn, pw + k * nn);
    double *E = w->E, *P = w->P;
    /* each entry's sum over the powers in their order from 0.0, the identity's c_0 added to the diagonal
     * after the first power's term instead of before it ((0 + c_0) + x = (0 + x) + c_0: the same bits) */
    if (kc > 1) {
        const double ce = m->coef[1], cp = m->coef[kc + 1];
        const double *pk = pw + nn;
        for (size_t i = 0; i < nn; i++) { E[i] = 0.0 + ce * pk[i]; P[i] = 0.0 + cp * pk[i]; }
    } else
        for (size_t i = 0; i < nn; i++) { E[i] = 0.0; P[i] = 0.0; }
    for (int i = 0; i < n2; i++) { E[(size_t)i * n2 + i] += 0.0 + m->coef[0]; P[(size_t)i * n2 + i] += 0.0 + m->coef[kc]; }
    for (int k = 2; k < kc; k++) {
        const double ce = m->coef[k], cp = m->coef[kc + k];
        const double *pk = pw + k * nn;
        for (size_t i = 0; i < nn; i++) { E[i] += ce * pk[i]; P[i] += cp * pk[i]; }
    }
    double *O = w->pw;          /* odd = A P (the powers are no longer needed) */
    state_times(r, A, P, O);
    double *D = w->D, *Phi = w->Phi;
    for (size_t i = 0; i < nn; i++) { D[i] = E[i] - O[i]; Phi[i] = E[i] + O[i]; }
    if (!lu(n2, D, w->piv_d)) return 0;
    lu_solve(n2, D, w->piv_d, Phi, n2);
    const int L = phi_levels(j);
    for (int k = 1; k <= L; k++) matmul(n2, Phi + (k - 1) * nn, Phi + (k - 1) * nn, Phi + k * nn);
    const size_t kept = (size_t)(L + 1) * nn;
    for (size_t i = 0; i < kept; i++) if (!isfinite(Phi[i])) return 0;
    if (apply) {        /* gamma_apply's P^T and Phi_L^T (a kept exponential is applied by gamma_kept) */
        transpose(n2, n2, P, w->Pt);
        transpose(n2, n2, Phi + (size_t)L * nn, w->Phit);
    }
    return 1;
}

/* F of (M, C, K) (state_matrix) and its exponential (exponential_of) */
static int exponential(const ldk_model *m, ws_t *w, int r, const double *Mlu, const int *piv, const double *K,
                       const double *C, double dt, expo_t *ex)
{
    state_matrix(w, r, Mlu, piv, K, C);
    return exponential_of(m, w, r, w->F, dt, 1, ex);
}

/* What a kept exponential is applied with (m->reuse_tol > 0), from exponential_of's factors of F (n2 x n2,
 * n2 = 2 r): PhiF = (e^(F dt))^T, e^(F dt) = D Phi_j D^-1 (the level L = phi_levels(j) squared j - L times more, as
 * ReducedIntegrator._gamma squares it), the LU factors of F's bottom-left block F_bl = -M^-1 K and its
 * bottom-right block F_br, kept as F_br^T (F = [[0, I], [F_bl, F_br]]: F^-1 [a; b] = [F_bl^-1 (b - F_br a); a]); 0: F_bl singular
 * or PhiF not finite */
static int kept_factors(const ldk_model *m, ws_t *w, int r, const double *F, const expo_t *ex)
{
    const int n2 = 2 * r;
    const size_t nn = (size_t)n2 * n2;
    const double *s = m->scale;
    const int L = phi_levels(ex->j);
    double *P = w->A, *T = w->E;
    memcpy(P, w->Phi + (size_t)L * nn, sizeof(double) * nn);
    for (int k = L; k < ex->j; k++) {
        matmul(n2, P, P, T);
        double *swap = P; P = T; T = swap;
    }
    for (int i = 0; i < n2; i++)
        for (int j = 0; j < n2; j++) w->PhiF[(size_t)j * n2 + i] = P[(size_t)i * n2 + j] / (s[j] / s[i]);
    for (size_t i = 0; i < nn; i++) if (!isfinite(w->PhiF[i])) return 0;
    for (int i = 0; i < r; i++)
        for (int j = 0; j < r; j++) {
            w->Fbl[(size_t)i * r + j] = F[(size_t)(r + i) * n2 + j];
            w->Fbr[(size_t)j * r + i] = F[(size_t)(r + i) * n2 + r + j];
        }
    return lu(r, w->Fbl, w->piv_b);
}

/* y = Gamma v of the kept exponential, Gamma = F^-1 (e^(F dt) - I) (kept_factors; v is not changed) */
static void gamma_kept(ws_t *w, int r, const double *v, double *y)
{
    const int n2 = 2 * r;
    double *t = w->gv;
    rows_sum(n2, n2, n2, v, 1, w->PhiF, t);      /* e^(F dt) v (PhiF holds its transpose: matvec's sums) */
    for (int i = 0; i < n2; i++) t[i] = t[i] - v[i];
    rows_sum(r, r, r, t, 1, w->Fbr, y);            /* F_br a, a = t_top (Fbr holds F_br^T) */
    for (int i = 0; i < r; i++) { y[i] = t[r + i] - y[i]; y[r + i] = t[i]; }
    lu_solve(r, w->Fbl, w->piv_b, y, 1);
}

/* The exponential of pass 1 with reuse (m->reuse_tol = tau > 0; ReducedIntegrator._kept_exponential): w->F of
 * the step is compared with the kept key's F_k (m->expo_keys' current slot). The key applies if it is of the
 * same step, dt within LDK_SAME_STEP dt_k of its dt_k (a host's step t_(k+1) - t_k varies in its last bits;
 * the exponential of dt_k is then taken, a relative error of at most that in the step's length), of the same
 * size n2 (the partition of the condensation), and if F has changed by
 * at most tau in the balanced infinity norm, ||D^-1 (F - F_k) D|| <= tau ||D^-1 F_k D|| (D = diag(s_k), the
 * balancing the key was made with, kept in it and handed on to the keys after it: a relative change, free of
 * the units of q and of time, that depends on the keys alone, not on the integrator's own balancing, which a
 * new instance takes from its own first step). Then the step uses
 * F_k's exponential (kept_factors: from the workspace if they are those of F_k's bits, else computed from F_k:
 * the same bits), w->dF = the bottom rows of F - F_k (the top rows are I - I = 0), and returns 1. Else it
 * computes F's exponential and its kept_factors, writes F into the other slot and its index into keys[1] (the
 * caller commits it, keys[0] = keys[1], once the step is taken: a step not taken leaves the key as it was) and
 * returns 0; -1: a failure. */
static int kept_exponential(const ldk_model *m, ws_t *w, int r, double dt)
{
    expo_t ex0 = {0, 0, 0.0}, *ex = &ex0;
    const int n2 = 2 * r;
    const size_t nn = (size_t)n2 * n2, slot_len = 2 + 2 * (size_t)m->r + 4 * (size_t)m->r * m->r;
    double *keys = m->expo_keys, *meta = w->ex_meta;
    const double *F = w->F;
    const int cur = keys[0] == 0.0 ? 0 : (keys[0] == 1.0 ? 1 : -1);
    if (cur >= 0) {
        const double *slot = keys + 2 + cur * slot_len, *s = slot + 2, *Fk = slot + 2 + 2 * m->r, dtk = slot[0];
        if (fabs(dt - dtk) <= LDK_SAME_STEP * dtk && slot[1] == (double)n2) {
            double dnorm = 0.0, knorm = 0.0;
            for (int i = 0; i < n2; i++) {
                double rd = 0.0, rk = 0.0;
                for (int j = 0; j < n2; j++) {
                    const double ratio = s[j] / s[i];
                    rd += fabs(F[(size_t)i * n2 + j] - Fk[(size_t)i * n2 + j]) * ratio;
                    rk += fabs(Fk[(size_t)i * n2 + j]) * ratio;
                }
                if (!(rd <= dnorm)) dnorm = rd;     /* NaN propagates (and refuses the key) */
                if (!(rk <= knorm)) knorm = rk;
            }
            if (dnorm <= m->reuse_tol * knorm) {
                if (!(meta[0] == 1.0 && meta[1] == dtk && meta[2] == (double)n2
                      && memcmp(w->ex_F, Fk, sizeof(double) * nn) == 0)) {
                    /* a restored key, or one whose factors were overwritten: computed again (of dt_k) */
                    meta[0] = 0.0;
                    if (!exponential_of(m, w, r, Fk, dtk, 0, ex) || !kept_factors(m, w, r, Fk, ex)) return -1;
                    memcpy(w->ex_F, Fk, sizeof(double) * nn);
                    meta[0] = 1.0; meta[1] = dtk; meta[2] = n2;
                }
                for (size_t i = 0; i < nn / 2; i++) w->dF[i] = F[nn / 2 + i] - Fk[nn / 2 + i];
                return 1;
            }
        }
    }
    meta[0] = 0.0;
    if (!exponential_of(m, w, r, F, dt, 0, ex) || !kept_factors(m, w, r, F, ex)) return -1;
    memcpy(w->ex_F, F, sizeof(double) * nn);
    meta[0] = 1.0; meta[1] = dt; meta[2] = n2;
    const int other = cur == 0 ? 1 : 0;
    double *slot = keys + 2 + other * slot_len;
    slot[0] = dt;
    slot[1] = n2;
    /* the balancing of the key before it (a restored key's: the chain keeps the first key's), else the integrator's */
    const double *s_new = cur >= 0 && keys[2 + cur * slot_len + 1] == (double)n2 ? keys + 2 + cur * slot_len + 2 : m->scale;
    memcpy(slot + 2, s_new, sizeof(double) * n2);
    memcpy(slot + 2 + 2 * m->r, F, sizeof(double) * nn);
    keys[1] = other;
    return 0;
}

/* y = Gamma v, Gamma = D_s Gamma_B D_s^-1 (Gamma_B of the balanced matrix); v is overwritten */
static void gamma_apply(const ldk_model *m, ws_t *w, int r, const expo_t *ex, double *v, double *y)
{
    const int n2 = 2 * r;
    const size_t nn = (size_t)n2 * n2;
    const double *s = m->scale;
    for (int i = 0; i < n2; i++) v[i] /= s[i];
    rows_sum(n2, n2, n2, v, 1, w->Pt, y);           /* Gamma_h v = (E - O)^-1 2 h_s P v */
    for (int i = 0; i < n2; i++) y[i] *= 2.0 * ex->hs;
    lu_solve(n2, w->D, w->piv_d, y, 1);
    const int L = phi_levels(ex->j);
    double *u = w->u;                                /* Phi_k y by 2^(k - L) products with Phi_L */
    for (int k = 0; k < ex->j; k++) {               /* Gamma_2h = (I + Phi_h) Gamma_h */
        const int level = k < L ? k : L;
        if (level < L) matvec(n2, n2, w->Phi + (size_t)level * nn, y, v);
        else rows_sum(n2, n2, n2, y, 1, w->Phit, v);        /* Phi_L y */
        for (int rep = 1; rep < (1 << (k - level)); rep++) {
            memcpy(u, v, sizeof(double) * n2);
            rows_sum(n2, n2, n2, u, 1, w->Phit, v);
        }
        for (int i = 0; i < n2; i++) y[i] += v[i];
    }
    for (int i = 0; i < n2; i++) y[i] *= s[i];
}

static double max_abs(int n, const double *x)
{
    double s = 0.0;
    for (int i = 0; i < n; i++) { const double a = fabs(x[i]); if (!(a <= s)) s = a; }
    return s;
}

/* ------------------------------------------------------------------ static condensation
 * (ReducedFourBarModel._condensation / _guyan): the last nc coordinates f = G s + h of the first
 * nd = r - nc, G = -K_ff^-1 K_fs, h = K_ff^-1 p_f */
static int condense_static(const ldk_model *m, ws_t *w, const double *K, const double *p, double *G, double *h)
{
    const int r = m->r, nc = m->nc, nd = r - nc, nr = nd + 1;
    for (int i = 0; i < nc; i++) {
        for (int j = 0; j < nc; j++) w->Kff[i * nc + j] = K[(nd + i) * r + nd + j];
        for (int j = 0; j < nd; j++) w->rhs[i * nr + j] = K[(nd + i) * r + j];
        w->rhs[i * nr + nd] = p[nd + i];
    }
    if (!lu(nc, w->Kff, w->piv_f)) return 0;
    lu_solve(nc, w->Kff, w->piv_f, w->rhs, nr);
    for (int i = 0; i < nc; i++) {
        for (int j = 0; j < nd; j++) G[i * nd + j] = -w->rhs[i * nr + j];
        h[i] = w->rhs[i * nr + nd];
    }
    return 1;
}

/* out = T^T X T, T = (I, G): W = X_(:, s) + X_(:, f) G, out = W_s + G^T W_f (nd x nd); each sum over k in
 * ascending order from 0, then added to the X_(:, s) or W_s term (rows at a time: the same bits as one entry
 * at a time) */
static void guyan(const ldk_model *m, ws_t *w, const double *X, const double *G, double *out)
{
    const int r = m->r, nc = m->nc, nd = r - nc;
    double *W = w->W, *acc = w->Kff;          /* Kff: room for r nd (the factors are formed after) */
    rows_times(r, nd, nc, X + nd, r, 1, G, nd, acc, nd);              /* X_(:, f) G */
    for (int i = 0; i < r; i++)
        for (int j = 0; j < nd; j++) W[i * nd + j] = X[(size_t)i * r + j] + acc[i * nd + j];
    rows_times(nd, nd, nc, G, 1, nd, W + (size_t)nd * nd, nd, acc, nd);   /* G^T W_f */
    for (int t = 0; t < nd * nd; t++) out[t] = W[t] + acc[t];
}

/* ------------------------------------------------------------------ the step (ReducedIntegrator.step) */
/* theta, omega, alpha of the crank motion motion[8] = (t0, theta0, omega0, alpha, jerk, jerk_rate, crackle, pop) at
 * t: the speed omega0 + alpha s + jerk s^2 / 2 + jerk_rate s^3 / 6 + crackle s^4 / 24 + pop s^5 / 120, s = t - t0,
 * with the arithmetic of linkdamp.kinematics.PolynomialCrankMotion.state (CrankMotion.state's when the last four
 * are 0, the cubic speed's when crackle = pop = 0) */
static void crank_at(const double *motion, double t, double *theta, double *wv, double *al)
{
    const double s = t - motion[0], a = motion[3], j = motion[4], q = motion[5], c = motion[6], p = motion[7];
    if (c == 0.0 && p == 0.0) {
        if (j == 0.0 && q == 0.0) {
            *theta = motion[1] + motion[2] * s + 0.5 * a * s * s;
            *wv = motion[2] + a * s;
            *al = a;
            return;
        }
        *theta = motion[1] + s * (motion[2] + s * (0.5 * a + s * (j / 6.0 + s * q / 24.0)));
        *wv = motion[2] + s * (a + s * (0.5 * j + s * q / 6.0));
        *al = a + s * (j + 0.5 * s * q);
        return;
    }
    *theta = motion[1] + s * (motion[2] + s * (0.5 * a + s * (j / 6.0 + s * (q / 24.0 + s * (c / 120.0
                                                                                    + s * p / 720.0)))));
    *wv = motion[2] + s * (a + s * (0.5 * j + s * (q / 6.0 + s * (c / 24.0 + s * p / 120.0))));
    *al = a + s * (j + s * (0.5 * q + s * (c / 6.0 + s * p / 24.0)));
}

/* g2: a copy of g's pointers with the crank state's own K, p and axial forces (w->K2, p2, axial2) */
static void second_geometry(const ws_t *w, const geo_t *g, geo_t *g2)
{
    *g2 = *g;
    g2->K = w->K2; g2->p = w->p2; g2->axial = w->axial2;
}

/* the step into z_out with the geometry of its midpoint into g (and, with condensation, of its end into
 * g_end: *have_end = 1) */
static int step_core(const ldk_model *m, ws_t *wp, geo_t *gp, geo_t *g_end, int *have_end, const double *z0,
                     double t0, double dt, const double *motion, double *z_out, double *info)
{
    const int r = m->r, n2 = 2 * r, nc = m->nc, nd = r - nc, d2 = 2 * nd, dd = nd * nd;
    ws_t w = *wp; geo_t g = *gp; expo_t ex = {0, 0, 0.0};
    *have_end = 0;
    info[0] = 0.0; info[1] = NAN; info[2] = 0.0;
    double *change_out = info + 1;
    const double norm0 = max_abs(n2, z0);
    if (!isfinite(norm0) || !isfinite(t0) || !(isfinite(dt) && dt > 0.0)) return LDK_FAIL;
    if (nc) {   /* (G, h) of the end's crank state (kept for the outputs there) */
        double theta, wv, al;
        crank_at(motion, t0 + dt, &theta, &wv, &al);
        if (!geometry(m, theta, wv, al, g_end)) return LDK_FAIL;
        *have_end = 1;
        if (!condense_static(m, &w, g_end->K, g_end->p, w.G_end, w.h_end)) return LDK_FAIL;
    }
    double theta, wv, al;
    crank_at(motion, t0 + 0.5 * dt, &theta, &wv, &al);
    if (!geometry(m, theta, wv, al, &g)) return LDK_FAIL;
    *gp = g;
    const double *Md = g.M, *Kd = g.K, *pd = g.p, *y0 = z0;
    if (nc) {   /* the condensed M_c, K_c = K_ss + K_sf G, p_c = p_s + G^T p_f; y0 = [s0; s0'] */
        if (!condense_static(m, &w, g.K, g.p, w.G_mid, w.h_mid)) return LDK_FAIL;
        const double *G = w.G_mid;
        guyan(m, &w, g.M, G, w.Mc);
        guyan(m, &w, g.C_lin, G, w.Clc);
        /* S T = S_s + S_f G (ns x nd), each sum over k from 0, then added to S_s */
        const int ns = m->n_el * (1 + m->ng);
        rows_times(ns, nd, nc, g.S + nd, r, 1, G, nd, w.ST, nd);          /* S_f G, then + S_s */
        for (int i = 0; i < ns; i++)
            for (int j = 0; j < nd; j++) w.ST[i * nd + j] = g.S[(size_t)i * r + j] + w.ST[i * nd + j];
        rows_times(nd, nd, nc, g.K + nd, r, 1, G, nd, w.Kc, nd);          /* K_sf G, then + K_ss */
        for (int i = 0; i < nd; i++) {
            for (int j = 0; j < nd; j++) w.Kc[i * nd + j] = g.K[i * r + j] + w.Kc[i * nd + j];
            double acc = 0.0;
            for (int k = 0; k < nc; k++) acc += G[k * nd + i] * g.p[nd + k];
            w.pc[i] = g.p[i] + acc;
            w.y0[i] = z0[i];
            w.y0[nd + i] = z0[r + i];
        }
        Md = w.Mc; Kd = w.Kc; pd = w.pc; y0 = w.y0;
    }
    /* M's LU factors (partial pivoting, as numpy.linalg.solve's) for M^-1 [K, C] and M^-1 f */
    const double *Mlu = w.Mlu; const int *piv_m = w.piv_m;
    if (nc) {
        memcpy(w.Mlu, Md, sizeof(double) * dd);
        if (!lu(nd, w.Mlu, w.piv_m)) return LDK_FAIL;
    } else if (!m_lu(m, &g, &Mlu, &piv_m)) return LDK_FAIL;     /* M of the midpoint's angle */
    const int forcing = m->iteration == 1, lti = !m->law;
    const int reuse = forcing && m->reuse_tol > 0.0 && m->expo_keys;   /* kept_exponential */
    const double *z_est = z0;
    int have_ex = 0, have_prev = 0, reused = 0;
    double change = NAN;
    for (int k = 1; k <= m->max_passes; k++) {
        double *fv = w.tmp;         /* the load f (nd,) */
        const double *Cd = w.C;
        /* a later pass of the forcing iteration needs only (C - C1) qd_est of the damping, not C: d of the
         * pass (w.x + 2 ns) against d of pass 1 (w.x + 4 ns); with a constant law (a later pass only with a
         * reused exponential) none */
        const int later = forcing && have_ex, delta = later && m->law;
        if (delta) {
            if (!damping_diagonal(m, &g, z_est, z_est + r, w.x)) return LDK_FAIL;
        } else if (later) {
        } else if (!nc) {
            if (!damping(m, &g, z_est, z_est + r, w.C, w.x)) return LDK_FAIL;
        } else if (!m->law) Cd = w.Clc;
        else {      /* C_c = T^T C_lin T + (S T)^T diag(d) (S T) / omega */
            const int ns = m->n_el * (1 + m->ng);
            if (!damping_diagonal(m, &g, z_est, z_est + r, w.x)) return LDK_FAIL;
            double *sds = g.scratch;
            gram(ns, nd, nd, w.ST, w.x + 2 * ns, sds, w.x + 3 * ns);
            const double inv_omega = 1.0 / g.omega;
            for (int t = 0; t < dd; t++) w.Cc[t] = w.Clc[t] + sds[t] * inv_omega;
            Cd = w.Cc;
        }
        if (delta) {
            /* f = p - (C - C1) qd_est = p - (S T)^T ((d - d1) (S T qd_est)) / omega   ((K - K1) is zero: K is of
             * the crank state only; S T = S without condensation) */
            const int ns = m->n_el * (1 + m->ng);
            const double *ST = nc ? w.ST : g.S, *d = w.x + 2 * ns, *d1 = w.x + 4 * ns;
            double *y = w.x + 3 * ns, *cv = w.acc;
            if (nc) matvec(ns, nd, ST, z_est + r, y);
            else rows_sum(ns, r, ns, z_est + r, 1, g.St, y);
            for (int i = 0; i < ns; i++) y[i] = (d[i] - d1[i]) * y[i];
            vecmat(ns, nd, nd, y, ST, cv);
            const double inv_omega = 1.0 / g.omega;
            for (int i = 0; i < nd; i++) fv[i] = pd[i] - cv[i] * inv_omega;
        } else if (later) memcpy(fv, pd, sizeof(double) * nd);
        else {      /* pass 1, every pass of the paper's iteration (a constant damping law returns after pass 1
                     * unless its exponential is a reused one) */
            if (reuse) {
                state_matrix(&w, nd, Mlu, piv_m, Kd, Cd);
                reused = kept_exponential(m, &w, nd, dt);
                if (reused < 0) return LDK_FAIL;
                if (!reused) info[2] += 1.0;
            } else {
                if (!exponential(m, &w, nd, Mlu, piv_m, Kd, Cd, dt, &ex)) return LDK_FAIL;
                info[2] += 1.0;
            }
            have_ex = 1;
            if (forcing && m->law) {       /* d of pass 1 */
                const int ns = m->n_el * (1 + m->ng);
                memcpy(w.x + 4 * ns, w.x + 2 * ns, sizeof(double) * ns);
            }
            matvec(d2, d2, w.F, y0, w.base);
            memcpy(fv, pd, sizeof(double) * nd);
        }
        memcpy(w.rate, w.base, sizeof(double) * d2);
        lu_solve(nd, Mlu, piv_m, fv, 1);            /* M^-1 f */
        for (int i = 0; i < nd; i++) w.rate[nd + i] += fv[i];
        double *zk = (k % 2) ? w.z : w.z_prev;      /* alternate: the other one is the previous pass */
        double *zp = (k % 2) ? w.z_prev : w.z;
        double *yk = nc ? w.y : zk;
        if (reused && k > 1) {
            /* the defect's rest (F - F_k) (y - y0), linear over the step through y_(k-1) - y0 = 2 (y_est - y0)
             * (pass 1: y_est = y0, none): its response W w, w = [0; (F - F_k) (y_(k-1) - y0)], W = F_k^-1 (Gamma -
             * dt I) / dt, is Gamma u / dt - u with u = F_k^-1 w = [F_bl^-1 w_bot; 0] (Gamma and F_k commute), so
             * y = Gamma (rate + u / dt) - u: one Gamma per pass */
            if (nc)
                for (int i = 0; i < nd; i++) {
                    w.de[i] = 2.0 * (z_est[i] - y0[i]);
                    w.de[nd + i] = 2.0 * (z_est[r + i] - y0[nd + i]);
                }
            else
                for (int i = 0; i < d2; i++) w.de[i] = 2.0 * (z_est[i] - y0[i]);
            matvec(nd, d2, w.dF, w.de, w.dFe);
            lu_solve(nd, w.Fbl, w.piv_b, w.dFe, 1);
            for (int i = 0; i < nd; i++) w.rate[i] += w.dFe[i] / dt;
            gamma_kept(&w, nd, w.rate, yk);
            for (int i = 0; i < nd; i++) yk[i] -= w.dFe[i];
        } else if (reuse) gamma_kept(&w, nd, w.rate, yk);
        else gamma_apply(m, &w, nd, &ex, w.rate, yk);
        for (int i = 0; i < d2; i++) yk[i] += y0[i];
        if (nc) {   /* z = [s; G s + h; s'; G s'] with (G, h) of the end */
            for (int i = 0; i < nd; i++) { zk[i] = yk[i]; zk[r + i] = yk[nd + i]; }
            for (int i = 0; i < nc; i++) {
                double a = 0.0, b = 0.0;
                for (int j = 0; j < nd; j++) { a += w.G_end[i * nd + j] * yk[j]; b += w.G_end[i * nd + j] * yk[nd + j]; }
                zk[nd + i] = a + w.h_end[i];
                zk[r + nd + i] = b;
            }
        }
        double sum = 0.0;
        for (int i = 0; i < n2; i++) sum += zk[i];
        memcpy(z_out, zk, sizeof(double) * n2);
        info[0] = k;
        if (!isfinite(sum)) return LDK_FAIL;
        if (lti && !reused) { *change_out = 0.0; return LDK_OK; }
        if (have_prev) {
            const double scale = fmax(max_abs(n2, zk), norm0);
            double diff = 0.0;
            for (int i = 0; i < n2; i++) { const double a = fabs(zk[i] - zp[i]); if (!(a <= diff)) diff = a; }
            change = scale > 0.0 ? diff / scale : (diff == 0.0 ? 0.0 : INFINITY);
            *change_out = change;
            if (change <= m->tol) return LDK_OK;
        }
        have_prev = 1;
        for (int i = 0; i < n2; i++) w.z_est[i] = 0.5 * (z0[i] + zk[i]);
        z_est = w.z_est;
        if (!forcing) have_ex = 0;
    }
    return LDK_NOT_CONVERGED;
}

/* info: passes, last relative change, exponentials computed. With m->nc > 0 the step advances the slow
 * state y = [s; s'] of the condensed equations and sets the condensed coordinates from it with (G, h)
 * of the step's end (ReducedIntegrator._python_step) */
int ldk_step(const ldk_model *m, const double *z0, double t0, double dt,
             double m_t0, double m_theta0, double m_omega0, double m_alpha, double m_jerk, double m_jerk_rate,
             double m_crackle, double m_pop,
             double *z_out, double *info)
{
    ws_t w; geo_t g, g_end;
    const double motion[8] = {m_t0, m_theta0, m_omega0, m_alpha, m_jerk, m_jerk_rate, m_crackle, m_pop};
    int have_end;
    layout(m, &w, &g);
    second_geometry(&w, &g, &g_end);
    return step_core(m, &w, &g, &g_end, &have_end, z0, t0, dt, motion, z_out, info);
}

/* ------------------------------------------------------------------ outputs (ReducedFourBarModel.outputs) */

/* the 11 outputs of the state z at the crank state of the geometry g (at crank angle theta);
 * homogeneous: their part linear in z (the load p and the rigid accelerations left out: the
 * outputs of z less those of the zero state); torque_only: out[10] alone (the coupler's crank-pin force
 * rows only: the same sums); given (not NULL): the accelerations q'' (r,), else those of the equations of
 * motion */
static int outputs_of(const ldk_model *m, ws_t *w, const geo_t *g, double theta, const double *z,
                      int homogeneous, int torque_only, const double *given, double *out)
{
    const int r = m->r, N = m->n_el;
    const double *q = z, *qd = z + r;
    const double *qdd = given;
    if (!given) {   /* qdd = M^-1 (p - C qd - K q) */
        double *a = w->rate, *cqd = w->tmp, *kq = w->base;
        if (!damping_force(m, g, q, qd, cqd, w->x)) return LDK_FAIL;
        rows_sum(r, r, r, q, 1, g->K, kq);          /* K q (K symmetric) */
        for (int i = 0; i < r; i++) a[i] = (homogeneous ? 0.0 : g->p[i]) - cqd[i] - kq[i];
        const double *L;
        if (!m_chol(m, g, &L)) return LDK_FAIL;
        chol_solve(r, L, a);
        qdd = a;
    }
    /* the features (3 r (3 + N) + 4: a q, axial_e (a q), a qdd, a qd / omega, kk) at the columns whose
     * coefficients are not all 0 (the other terms of the sums are exact zeros), then their sums */
    double *f = w->F;
    double vals[2][5];
    const double inv_omega = 1.0 / g->omega;
    for (int link = 0; link < (torque_only ? 1 : 2); link++) {
        const double *a = g->a + 9 * link;          /* (1, cos, sin) of the link */
        const double *ax = g->axial + N * link;
        const double *kk = link ? g->k_r : g->k_c;
        const int nz = torque_only ? m->nz_t : link ? m->nz_r : m->nz_c;
        const int *term = m->z_cols + 4 * (torque_only ? m->nz_c + m->nz_r : link ? m->nz_c : 0);
        const double *coef = m->z_out + (torque_only ? 5 * m->nz_c + 3 * m->nz_r : link ? 5 * m->nz_c : 0);
        for (int t = 0; t < nz; t++, term += 4) {   /* the columns' indices decoded by kernel.py */
            double v;
            switch (term[0]) {
                case 0: v = a[term[1]] * q[term[2]]; break;
                case 1: v = ax[term[3]] * (a[term[1]] * q[term[2]]); break;
                case 2: v = a[term[1]] * qdd[term[2]]; break;
                case 3: v = (a[term[1]] * qd[term[2]]) * inv_omega; break;
                default: v = homogeneous ? 0.0 : kk[term[2]];
            }
            f[t] = v;
        }
        matvec(torque_only ? 2 : link ? 3 : 5, nz, coef, f, torque_only ? vals[0] + 3 : vals[link]);
    }
    const double *c = vals[0], *rk = vals[1];
    const double c3 = g->a[1], s3 = g->a[2];
    const double fx = c3 * c[3] - s3 * c[4], fy = s3 * c[3] + c3 * c[4];
    if (torque_only) { out[10] = g->kin.ax * fy - g->kin.ay * fx; return LDK_OK; }
    out[0] = c[0] + c[1]; out[1] = rk[0] + rk[1];
    out[2] = c[0]; out[3] = c[1]; out[4] = rk[0]; out[5] = rk[1];
    out[6] = c[2]; out[7] = rk[2];
    out[8] = theta; out[9] = g->kin.phi4;
    out[10] = g->kin.ax * fy - g->kin.ay * fx;
    return LDK_OK;
}

/* the rocker's strain amplitude (ReducedFourBarModel.rocker_strain_amplitude, "instantaneous") of q at the
 * crank angle of g: max over its Gauss points of |eps_n| + h/2 |kappa|, (eps_n; kappa) = S q */
static double rocker_amplitude(const ldk_model *m, const geo_t *g, const double *q, double *x)
{
    const int r = m->r, N = m->n_el, ng = m->ng;
    rows_sum(N * (1 + ng), r, N * (1 + ng), q, 1, g->St, x);
    double amp = 0.0;
    for (int e = 0; e < N; e++)
        for (int j = 0; j < ng; j++) {
            const double a = fabs(x[e]) + m->half_h * fabs(x[N + e * ng + j]);
            if (!(a <= amp)) amp = a;      /* NaN propagates */
        }
    return amp;
}

/* the outputs of z at t (ldk_outputs); amp (not NULL): the rocker's strain amplitude there too */
static int outputs_at(const ldk_model *m, double t, const double *z, const double *motion, double *out, double *amp)
{
    ws_t w; geo_t g;
    layout(m, &w, &g);
    double theta, wv, al;
    crank_at(motion, t, &theta, &wv, &al);
    if (!geometry(m, theta, wv, al, &g)) return LDK_FAIL;
    const int status = outputs_of(m, &w, &g, theta, z, 0, 0, NULL, out);
    if (status == LDK_OK && amp) *amp = rocker_amplitude(m, &g, z, w.x);
    return status;
}

/* out: coupler mid strain, rocker mid strain, coupler axial, coupler bending, rocker axial, rocker bending,
 * coupler mid deflection, rocker mid deflection, crank angle, rocker angle, crank torque */
int ldk_outputs(const ldk_model *m, double t, const double *z,
                double m_t0, double m_theta0, double m_omega0, double m_alpha, double m_jerk, double m_jerk_rate,
             double m_crackle, double m_pop,
                double *out)
{
    const double motion[8] = {m_t0, m_theta0, m_omega0, m_alpha, m_jerk, m_jerk_rate, m_crackle, m_pop};
    return outputs_at(m, t, z, motion, out, NULL);
}

/* Step-mean crank torque (linkdamp.fourbar.outputs.step_mean_crank_torque, the same arithmetic): the
 * mean of the crank torque over the step [t0, t0 + dt] from z0 to z1, from the moments of the step's
 * frozen solution (matrices at the midpoint and the mean end state) and the torque's coefficients
 * linear over the step. g_mid, g_end: the geometries of the step's midpoint and end when known (NULL:
 * computed here; g_mid's storage is then reused for the step's start); g: storage for those computed.
 * *out: the mean [N m]. */
static int mean_torque(const ldk_model *m, ws_t *wp, geo_t *g, const geo_t *g_mid, const geo_t *g_end,
                       double t0, double dt, const double *z0, const double *z1, const double *motion, double *out)
{
    const int r = m->r, n2 = 2 * r, rr = r * r;
    ws_t w = *wp;
    double *zm = w.A, *mean = zm + n2, *moment = mean + n2, *vs = moment + n2, *as = vs + r;
    double *res = w.A + 3 * n2 * 2;   /* the outputs of one evaluation (11) */
    double *Kch = w.E;     /* K's Cholesky factor (K of the midpoint: symmetric positive definite) */
    double theta, wv, al;
    const double tm = t0 + 0.5 * dt, t1 = t0 + dt;
    for (int i = 0; i < n2; i++) zm[i] = 0.5 * (z0[i] + z1[i]);
    crank_at(motion, tm, &theta, &wv, &al);
    if (!g_mid) {
        if (!geometry(m, theta, wv, al, g)) return LDK_FAIL;
        g_mid = g;
    } else touch(m, g_mid);
    const geo_t *gm = g_mid;
    /* C of the mean state (its d kept in w.x), applied to vectors (C_lin v + S^T (d S v) / omega) */
    if (m->law && !damping_diagonal(m, gm, zm, zm + r, w.x)) return LDK_FAIL;
    memcpy(Kch, gm->K, sizeof(double) * rr);
    if (!chol(r, Kch)) return LDK_FAIL;
    /* K mean_q = p dt - M dv - C dq;  vs = dt (q0 + q1) / 2 - mean_q;  as = dt (v0 + v1) / 2 - dq */
    double *dq = w.base, *cv = w.tmp, *dv = w.u, *mv = w.u + r;
    for (int i = 0; i < r; i++) { dq[i] = z1[i] - z0[i]; dv[i] = z1[r + i] - z0[r + i]; }
    damping_apply(m, gm, dq, cv, w.x);
    rows_sum(r, r, r, dv, 1, gm->M, mv);        /* M dv (M symmetric) */
    for (int i = 0; i < r; i++) mean[i] = gm->p[i] * dt - mv[i] - cv[i];
    chol_solve(r, Kch, mean);
    for (int i = 0; i < r; i++) {
        vs[i] = 0.5 * dt * (z0[i] + z1[i]) - mean[i];
        as[i] = 0.5 * dt * (z0[r + i] + z1[r + i]) - (z1[i] - z0[i]);
    }
    /* K moment_q = -(M as + C vs) */
    damping_apply(m, gm, vs, cv, w.x);
    rows_sum(r, r, r, as, 1, gm->M, mv);
    for (int i = 0; i < r; i++) {
        moment[i] = -(mv[i] + cv[i]);
        moment[r + i] = vs[i];
    }
    chol_solve(r, Kch, moment);
    const double dt2 = dt * dt;     /* the moment / dt^2: state-sized, its torque kept beside T_t(0) */
    for (int i = 0; i < n2; i++) moment[i] /= dt2;
    /* the mean state (mean_q / dt, dq / dt) and its q'' = dv / dt, the mean acceleration (which the frozen
     * equation gives it: not solved for again) */
    double *qm = w.x + 5 * m->n_el * (1 + m->ng);
    for (int i = 0; i < r; i++) { mean[r + i] = (z1[i] - z0[i]) / dt; mean[i] /= dt; qm[i] = dv[i] / dt; }
    if (outputs_of(m, &w, gm, theta, mean, 0, 1, qm, res) != LDK_OK) return LDK_FAIL;
    const double tmean = res[10];
    double slope = 0.0;
    const double times[2] = {t1, t0}, sign[2] = {1.0, -1.0};
    const geo_t *known[2] = {g_end, NULL};
    for (int k = 0; k < 2; k++) {     /* L_t1 - L_t0 of the moment: its outputs less the zero state's */
        const geo_t *gk = known[k];
        crank_at(motion, times[k], &theta, &wv, &al);
        if (!gk) {
            if (!geometry(m, theta, wv, al, g)) return LDK_FAIL;
            gk = g;
        } else touch(m, gk);
        if (outputs_of(m, &w, gk, theta, moment, 1, 1, NULL, res) != LDK_OK) return LDK_FAIL;
        slope += sign[k] * res[10];
    }
    *out = tmean + slope;
    return isfinite(*out) ? LDK_OK : LDK_FAIL;
}

/* out[0]: the step-mean crank torque [N m] (mean_torque) */
int ldk_step_mean_torque(const ldk_model *m, double t0, double dt, const double *z0, const double *z1,
                         double m_t0, double m_theta0, double m_omega0, double m_alpha, double m_jerk,
                         double m_jerk_rate, double m_crackle, double m_pop, double *out)
{
    const double motion[8] = {m_t0, m_theta0, m_omega0, m_alpha, m_jerk, m_jerk_rate, m_crackle, m_pop};
    ws_t w; geo_t g;
    layout(m, &w, &g);
    return mean_torque(m, &w, &g, NULL, NULL, t0, dt, z0, z1, motion, out);
}

/* One internal step and what the FMU takes from it (ElasticLinkage.advance) in one call: ldk_step; if it
 * converged and `mean`, the step-mean crank torque (ldk_step_mean_torque) into out[0] (info[3] = 1; 0: not
 * computed, the caller computes it when it needs it); with `outputs`, the 11 outputs at t_out (ldk_outputs) into out[1..11], the rocker's
 * strain amplitude there into out[12] and |q| of z_out into out[13] (info[4] = 1; 0: not computed). The
 * crank states' matrices are shared through the angle cache: the same numbers as the separate calls. */
int ldk_advance(const ldk_model *m, const double *z0, double t0, double dt,
                double m_t0, double m_theta0, double m_omega0, double m_alpha, double m_jerk, double m_jerk_rate,
             double m_crackle, double m_pop,
                int outputs, int mean, double t_out, double *z_out, double *info, double *out)
{
    const double motion[8] = {m_t0, m_theta0, m_omega0, m_alpha, m_jerk, m_jerk_rate, m_crackle, m_pop};
    ws_t w; geo_t g, g_end;
    int have_end;
    layout(m, &w, &g);
    second_geometry(&w, &g, &g_end);
    info[3] = 0.0; info[4] = 0.0;
    const int status = step_core(m, &w, &g, &g_end, &have_end, z0, t0, dt, motion, z_out, info);
    if (status != LDK_OK) return status;
    /* the step's end (its geometry: that of the step when condensed, else computed here) */
    const double t1 = t0 + dt;
    if (!have_end) {
        double theta, wv, al;
        crank_at(motion, t1, &theta, &wv, &al);
        have_end = geometry(m, theta, wv, al, &g_end);
    }
    /* the midpoint's geometry g, then g's storage for the start */
    if (mean && have_end && mean_torque(m, &w, &g, &g, &g_end, t0, dt, z0, z_out, motion, out) == LDK_OK)
        info[3] = 1.0;
    if (outputs) {
        double theta, wv, al;
        crank_at(motion, t_out, &theta, &wv, &al);
        const geo_t *go = &g_end;
        int ok = have_end;
        if (!(t_out == t1)) { ok = geometry(m, theta, wv, al, &g); go = &g; }
        else if (ok) touch(m, go);
        if (ok && outputs_of(m, &w, go, theta, z_out, 0, 0, NULL, out + 1) == LDK_OK) {
            out[12] = rocker_amplitude(m, go, z_out, w.x);
            double s = 0.0;
            for (int i = 0; i < m->r; i++) s += z_out[i] * z_out[i];
            out[13] = sqrt(s);
            info[4] = 1.0;
        }
    }
    return status;
}

/* ldk_advance with its scalar arguments in one block (one foreign call with four pointers from Python:
 * kernel.py's ReducedKernel.advance): args = [t0, dt, outputs (0 or 1), t_out, the crank motion (t0, theta0,
 * omega0, alpha, jerk, jerk_rate, crackle, pop), mean torque (0: computed, 1: not, 2: the step-mean torque
 * alone, ldk_step_mean_torque of the step from z0 to z_out, into res[5]), lean (0: no; 1: the lean step of
 * ElasticLinkage.do_step, 2: the same with z0 the last step's z, copied here from z_out), the strain limit of
 * the lean step's check]; res = [info (5), out (14), the lean step's check].
 *
 * The lean step's check (res[19] = 1, else 0): the step converged (LDK_OK) with its outputs and, where asked
 * for, its mean torque, the six strains
 * out[1..6] within [-limit, limit] (NaN not) and, s = the mean torque's (0.0 + dt out[0]) / dt where computed,
 * else 0.0, then s += out[1], ..., out[13] in that order finite (ElasticLinkage.do_step's check in Python:
 * its sum(extra, start) of floats) */
int ldk_advance_block(const ldk_model *m, const double *args, double *z0, double *z_out, double *res)
{
    if (args[12] == 2.0)
        return ldk_step_mean_torque(m, args[0], args[1], z0, z_out, args[4], args[5], args[6], args[7], args[8],
                                    args[9], args[10], args[11], res + 5);
    if (args[13] == 2.0) memcpy(z0, z_out, sizeof(double) * 2 * m->r);
    const int status = ldk_advance(m, z0, args[0], args[1], args[4], args[5], args[6], args[7], args[8], args[9],
                                   args[10], args[11], args[2] != 0.0, args[12] == 0.0, args[3], z_out, res, res + 5);
    if (args[13] != 0.0) {
        const double lim = args[14], dt = args[1], *out = res + 5;
        /* a mean torque asked for (args[12] 0) that the kernel could not compute sends the step to the general
         * path, which computes it in Python and refuses the step where it is not finite */
        int ok = status == LDK_OK && res[4] != 0.0 && (args[12] != 0.0 || res[3] != 0.0);
        for (int i = 1; ok && i <= 6; i++) ok = -lim <= out[i] && out[i] <= lim;
        if (ok) {
            double s = res[3] != 0.0 ? (0.0 + dt * out[0]) / dt : 0.0;
            for (int i = 1; i <= 13; i++) s += out[i];
            ok = isfinite(s);
        }
        res[19] = ok ? 1.0 : 0.0;
    }
    return status;
}
