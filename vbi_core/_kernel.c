/* The stepper's hot loop in C: the same arithmetic as Stepper._step_numpy,
 * one call per time step instead of ~80 small numpy calls (whose fixed cost,
 * not their arithmetic, dominates a step).  Built by vbi_core/ckernel.py; the
 * numpy path remains the reference and the fallback.
 *
 * All arrays are C-contiguous float64 unless noted; shapes in comments use
 * c = cars, w = wheelsets per car, f = free coordinates per car, i = 3 w
 * interface rows per car, N = modes, nin = columns of the per-car input w.
 */
#include <math.h>
#include <stdlib.h>
#include <string.h>
#include <stdint.h>

typedef struct {
    /* sizes */
    long nc, nw, nf, ni, nb, nin;
    /* geometry */
    double *offsets;            /* (c w) */
    double *mode_base; /* (nm + 2, i_per_ws * N) = rows of (3, N) */
    double mode_scale, mode_offset; long mode_n;
    double *track_base; /* (nt + 2, 9) */
    double track_scale, track_offset; long track_n;
    double *mode_d1_base, *mode_d2_base; /* Φ', Φ'' on the mode grid */
    /* condensed matrices */
    double *w_matrix;  /* (c, f + i, nin) */
    double *w_const;   /* (c, f + i) */
    double *g_fi;      /* (c, f, i) */
    double *d_ii;      /* (c, i, i) */
    double *bridge_diag;    /* (N) */
    double *bridge_history; /* (3, N) */
    double *nm_update;      /* (3, 3) */
    double *nm_gain;        /* (3) */
    /* per-car strides of the condensed matrices: 0 when every car shares them
     * (a train of identical cars), so one small matrix serves all and stays in cache */
    long w_stride, wc_stride, g_stride, d_stride;
    /* contact */
    double *mask;       /* (c w) 1 or 0 */
    double *rem_base, *rem_diff; /* (nr, 4) */
    double rem_y0, rem_inv_dy; long rem_n;
    double *rem_coef;   /* (c w, 2, 3) */
    double *speed_coef; /* (c w, 2, 2) */
    double *static_load; /* (c w) */
    double roll1, y_limit;
    /* state and work buffers */
    double *state;   /* (3, c f + N) */
    double *state_new;
    double *z;       /* (c, w, 4) */
    double *phi;     /* (c i, N) */
    double *track;   /* (c i, 3) */
    double *phi_state; /* (c i, 3) */
    double *w;       /* (c, nin) */
    double *out;     /* (c, f + i) */
    double *u;       /* (c i) */
    double *r;       /* (c i) */
    double *ci;      /* (c, w, 5) */
    double *s_inv;      /* (N, N): S⁻¹ of the last refresh (vbi_refresh) */
    long *piv;       /* (N) */
    double *hb, *qb, *dq, *rhs, *qnew, *tmp; /* (N), (N), (N), (N), (c f + N), (max) */
    /* error report */
    long err_index; double err_value;
    /* the recorder's block buffers: (rows, …) copies of state, u, r, ci */
    double *rec_state, *rec_u, *rec_r, *rec_ci;
    /* and each row's time, leading-wheelset position and speed: (rows) */
    double *rec_time, *rec_position, *rec_speed;
    /* full-rate peaks (vbi_core.step_state PEAKS, the numbers of sinks.PeakTracker) */
    double *peaks;
    long n_stations;
    double *station_vertical, *station_lateral; /* (n_st, N) mode shapes at the stations */
    long *carbody_slot;  /* (c, 2): free-coordinate index of the car body's y and z in its car, -1 none */
    double *wheel_p0;    /* (c w 2) static wheel load, NaN where no wheelset */
    double *ws_valid;    /* (c w) 1 for a real wheelset, 0 for padding */
    double *f11, *f12;   /* (c w) creep coefficients */
    double *geo_base, *geo_diff; /* (5, geo_n) contact table r_L, r_R, δ_L, δ_R, roll and forward differences */
    double geo_inv_dy, geo_offset, geo_tmax; long geo_n;
    double half_gauge, r0, h1, g1;
    /* (c w) 1 where the wheelset is on the bridge (its mode-shape rows are not zero), from the kinematics */
    long *on_bridge;
    /* W's factors, W w = [q_f; 0] + T (B' w) (vbi_core.system.CondensedSystem rhs_matrix, rhs_solve), or cp_val
     * NULL (then W itself): B's nonzero entries row by row, car c's row a at cp_ptr[c cp_stride + a] ..
     * cp_ptr[c cp_stride + a + 1] of cp_col, cp_val; T (c, f + i, f) */
    long *cp_ptr, *cp_col;
    double *cp_val;
    long cp_stride;
    double *t_solve;
    long t_stride;
    /* the state columns a recorder keeps (q and a rows of each): the car bodies' coordinates, then the modes */
    long *rec_index;
    long rec_n;
    /* (N): bit k set where the mode's shapes reach interface component k (z, roll, y; vbi_core.system.mode_support);
     * a lockstep batch's products skip a component's rows for the modes without it.  NULL: every mode reaches all */
    long *mode_support;
} vbi_ctx;

/* Copy the current step into row k of the recorder's block: the q and a rows of the state's columns
 * rec_index (no response reads the velocities nor a car's coordinates but its body's: step_state's
 * record_rows, record_cols), and the wheel–rail forces' inputs u, r, ci where the recorder takes them
 * (NULL: its sinks read no wheel force). */
void vbi_capture(vbi_ctx *c, long k) {
    long ntot = c->nc * c->nf + c->nb, nrow = c->nc * c->ni, n = c->rec_n;
    double *q = c->rec_state + k * 2 * n, *a = q + n;
    for (long i = 0; i < n; i++) { q[i] = c->state[c->rec_index[i]]; a[i] = c->state[2 * ntot + c->rec_index[i]]; }
    if (c->rec_u) memcpy(c->rec_u + k * nrow, c->u, sizeof(double) * nrow);
    if (c->rec_r) memcpy(c->rec_r + k * nrow, c->r, sizeof(double) * nrow);
    if (c->rec_ci) memcpy(c->rec_ci + k * c->nc * c->nw * 5, c->ci, sizeof(double) * c->nc * c->nw * 5);
}

#define AT2(a, n1, i, j) ((a)[(i) * (n1) + (j)])

/* The v4 build's 512-bit forms of the step's short dot products: gcc tuned for skylake-avx512 vectorises the
 * `omp simd` loops with 256-bit vectors and finishes N = 70 with scalar code; these take 8 lanes a load, the
 * tail of a row as one masked load, and reduce 8 sums at once (hsum8) instead of one horizontal sum each. */
#if defined(__AVX512F__)
#include <immintrin.h>
#define VBI_ZMM 1
/* lane r: the sum of s_r's lanes (a transpose-add tree: 14 shuffles and 7 adds for the 8 sums) */
static inline __m512d hsum8(__m512d s0, __m512d s1, __m512d s2, __m512d s3, __m512d s4, __m512d s5, __m512d s6,
                            __m512d s7) {
    __m512d a = _mm512_add_pd(_mm512_unpacklo_pd(s0, s1), _mm512_unpackhi_pd(s0, s1));
    __m512d b = _mm512_add_pd(_mm512_unpacklo_pd(s2, s3), _mm512_unpackhi_pd(s2, s3));
    __m512d c = _mm512_add_pd(_mm512_unpacklo_pd(s4, s5), _mm512_unpackhi_pd(s4, s5));
    __m512d d = _mm512_add_pd(_mm512_unpacklo_pd(s6, s7), _mm512_unpackhi_pd(s6, s7));
    __m512d e = _mm512_add_pd(_mm512_shuffle_f64x2(a, b, 0x88), _mm512_shuffle_f64x2(a, b, 0xdd));
    __m512d f = _mm512_add_pd(_mm512_shuffle_f64x2(c, d, 0x88), _mm512_shuffle_f64x2(c, d, 0xdd));
    return _mm512_add_pd(_mm512_shuffle_f64x2(e, f, 0x88), _mm512_shuffle_f64x2(e, f, 0xdd));
}
/* the first n & 7 lanes (a row's tail) */
static inline __mmask8 tail_mask(long n) { return (__mmask8)((1u << (n & 7)) - 1); }

/* lane r: Σ_t a[t] b_r[t], t < k: one load of a serves the 8 rows */
static inline __m512d dot8(const double *restrict a, const double *b0, const double *b1, const double *b2,
                           const double *b3, const double *b4, const double *b5, const double *b6, const double *b7,
                           long k) {
    __m512d s0 = _mm512_setzero_pd(), s1 = s0, s2 = s0, s3 = s0, s4 = s0, s5 = s0, s6 = s0, s7 = s0;
    long t = 0;
    for (; t + 8 <= k; t += 8) {
        __m512d x = _mm512_loadu_pd(a + t);
        s0 = _mm512_fmadd_pd(_mm512_loadu_pd(b0 + t), x, s0); s1 = _mm512_fmadd_pd(_mm512_loadu_pd(b1 + t), x, s1);
        s2 = _mm512_fmadd_pd(_mm512_loadu_pd(b2 + t), x, s2); s3 = _mm512_fmadd_pd(_mm512_loadu_pd(b3 + t), x, s3);
        s4 = _mm512_fmadd_pd(_mm512_loadu_pd(b4 + t), x, s4); s5 = _mm512_fmadd_pd(_mm512_loadu_pd(b5 + t), x, s5);
        s6 = _mm512_fmadd_pd(_mm512_loadu_pd(b6 + t), x, s6); s7 = _mm512_fmadd_pd(_mm512_loadu_pd(b7 + t), x, s7);
    }
    if (t < k) {
        __mmask8 m = tail_mask(k);
        __m512d x = _mm512_maskz_loadu_pd(m, a + t);
        s0 = _mm512_fmadd_pd(_mm512_maskz_loadu_pd(m, b0 + t), x, s0); s1 = _mm512_fmadd_pd(_mm512_maskz_loadu_pd(m, b1 + t), x, s1);
        s2 = _mm512_fmadd_pd(_mm512_maskz_loadu_pd(m, b2 + t), x, s2); s3 = _mm512_fmadd_pd(_mm512_maskz_loadu_pd(m, b3 + t), x, s3);
        s4 = _mm512_fmadd_pd(_mm512_maskz_loadu_pd(m, b4 + t), x, s4); s5 = _mm512_fmadd_pd(_mm512_maskz_loadu_pd(m, b5 + t), x, s5);
        s6 = _mm512_fmadd_pd(_mm512_maskz_loadu_pd(m, b6 + t), x, s6); s7 = _mm512_fmadd_pd(_mm512_maskz_loadu_pd(m, b7 + t), x, s7);
    }
    return hsum8(s0, s1, s2, s3, s4, s5, s6, s7);
}
#endif

/* Linear interpolation between rows i and i + 1 (rows `stride` long) of a table at fractional index t,
 * 0 ≤ t < n + 1 (the caller has checked: both rows exist), of their first n columns from base; the forward
 * difference is formed here as numpy forms the tables' stored ones (UniformTable.diff), so the same numbers. */
static void gather_run(const double *base, long stride, long n, double t, double *dst) {
    long i = (long)t;
    double f = t - (double)i;
    const double *b = base + i * stride, *e = b + stride;
    for (long j = 0; j < n; j++) dst[j] = (e[j] - b[j]) * f + b[j];
}

/* gather_run of whole rows */
static void gather_rows(const double *base, long ncol, double t, double *dst) { gather_run(base, ncol, ncol, t, dst); }

/* columns k and k + 1 of a row updated by pivot rows k, k + 1 with multipliers f0, f1: they restart from
 * zero at their own pivot (the identity's columns).  Set after the row's pass, as a scalar store just before
 * it would stall the pass's wide loads of the same line (a store is not forwarded to a wider load). */
static inline void gj2_cols(double *r, long k, const double *rk, const double *rl, double f0, double f1) {
    r[k] = 0.0 - f0 * rk[k] - f1 * rl[k];
    r[k + 1] = 0.0 - f1 * rl[k + 1];
}

/* The explicit inverse of a, row-major, in place: Gauss–Jordan elimination with partial pivoting
 * (the pivot of column k the first row ≥ k of largest |a|, as an LU factorisation takes it; piv[k]
 * the row swapped with row k), the column interchanges undone at the end.  Returns 0, or the
 * failing column + 1 (an exactly zero pivot: a singular matrix).  A step then solves with a dense
 * matrix–vector product (inv_apply) instead of two triangular solves: the rows of a product are
 * independent (they overlap and vectorise) where a triangular solve waits on each unknown in turn.
 * The inversion is N³ multiply–adds, once per refresh, each a whole-row update (N long, vectorised);
 * measured faster than an LU factorisation followed by the inverse from its factors (dgetri's steps).
 * Two pivots per pass over the matrix: a row update is bound by loads and stores (2 loads and a store per
 * multiply–add), one by both pivot rows at once takes 3 and a store for two, and four rows at a time share
 * each load of the pivot rows (6 loads and 4 stores for eight).  Pivot k + 1 is still partial pivoting's
 * choice: column k + 1 as pivot k leaves it is formed first (O(n)), by the row update's own expression, so
 * every element gets the one-pivot elimination's multiply–adds in its order: the same numbers (compared
 * to the bit on random and real S, in the three builds).  Paper-2014's S (N = 70): 0.58x the time of one
 * pivot per pass; four pivots per pass (one row at a time) and 512-bit vectors were slower than two. */
static long gj_invert(double *a, long n, long *piv) {
    long k = 0, rows[n > 0 ? n : 1]; /* the rows a pass updates */
    for (; k + 2 <= n; k += 2) {
        long p = k; double best = fabs(a[k * n + k]);
        for (long i = k + 1; i < n; i++) { double v = fabs(a[i * n + k]); if (v > best) { best = v; p = i; } }
        piv[k] = p;
        if (best == 0.0) return k + 1;
        double *rk = a + k * n, *rl = rk + n;
        if (p != k) { double *rp = a + p * n; for (long j = 0; j < n; j++) { double t = rk[j]; rk[j] = rp[j]; rp[j] = t; } }
        double d = 1.0 / rk[k];
        rk[k] = 1.0; /* the identity's column k, which the inverse takes over */
        _Pragma("omp simd")
        for (long j = 0; j < n; j++) rk[j] *= d;
        double g = rk[k + 1];
        long p1 = k + 1; double best1 = fabs(rl[k + 1] - rl[k] * g);
        for (long i = k + 2; i < n; i++) {
            double v = fabs(a[i * n + k + 1] - a[i * n + k] * g);
            if (v > best1) { best1 = v; p1 = i; }
        }
        piv[k + 1] = p1;
        if (best1 == 0.0) return k + 2;
        /* rows k + 1 and p1 exchanged before pivot k reaches them: that update is row by row */
        if (p1 != k + 1) { double *rp = a + p1 * n; for (long j = 0; j < n; j++) { double t = rl[j]; rl[j] = rp[j]; rp[j] = t; } }
        double f = rl[k];
        rl[k] = 0.0;
        _Pragma("omp simd")
        for (long j = 0; j < n; j++) rl[j] -= f * rk[j];
        double d1 = 1.0 / rl[k + 1];
        rl[k + 1] = 1.0;
        _Pragma("omp simd")
        for (long j = 0; j < n; j++) rl[j] *= d1;
        /* the other rows with work (a multiplier not zero), four at a time */
        long m = 0;
        for (long i = 0; i < n; i++)
            if (i != k && i != k + 1 && (a[i * n + k] != 0.0 || a[i * n + k + 1] != 0.0)) rows[m++] = i;
        long q = 0;
        for (; q + 4 <= m; q += 4) {
            double *r0 = a + rows[q] * n, *r1 = a + rows[q + 1] * n, *r2 = a + rows[q + 2] * n, *r3 = a + rows[q + 3] * n;
            double e0 = r0[k], e1 = r1[k], e2 = r2[k], e3 = r3[k];
            double h0 = r0[k + 1] - e0 * g, h1 = r1[k + 1] - e1 * g, h2 = r2[k + 1] - e2 * g, h3 = r3[k + 1] - e3 * g;
            _Pragma("omp simd")
            for (long j = 0; j < n; j++) {
                double x = rk[j], y = rl[j];
                r0[j] = r0[j] - e0 * x - h0 * y; r1[j] = r1[j] - e1 * x - h1 * y;
                r2[j] = r2[j] - e2 * x - h2 * y; r3[j] = r3[j] - e3 * x - h3 * y;
            }
            gj2_cols(r0, k, rk, rl, e0, h0); gj2_cols(r1, k, rk, rl, e1, h1); gj2_cols(r2, k, rk, rl, e2, h2); gj2_cols(r3, k, rk, rl, e3, h3);
        }
        for (; q < m; q++) { /* the last few alone */
            double *r0 = a + rows[q] * n, e0 = r0[k], h0 = r0[k + 1] - e0 * g;
            _Pragma("omp simd")
            for (long j = 0; j < n; j++) r0[j] = r0[j] - e0 * rk[j] - h0 * rl[j];
            gj2_cols(r0, k, rk, rl, e0, h0);
        }
        /* row k by pivot k + 1 last: the other rows' updates read it as pivot k left it */
        _Pragma("omp simd")
        for (long j = 0; j < n; j++) rk[j] -= g * rl[j];
        rk[k + 1] = 0.0 - g * rl[k + 1];
    }
    for (; k < n; k++) {
        long p = k; double best = fabs(a[k * n + k]);
        for (long i = k + 1; i < n; i++) { double v = fabs(a[i * n + k]); if (v > best) { best = v; p = i; } }
        piv[k] = p;
        if (best == 0.0) return k + 1;
        double *rk = a + k * n;
        if (p != k) { double *rp = a + p * n; for (long j = 0; j < n; j++) { double t = rk[j]; rk[j] = rp[j]; rp[j] = t; } }
        double d = 1.0 / rk[k];
        rk[k] = 1.0; /* the identity's column k, which the inverse takes over */
        _Pragma("omp simd")
        for (long j = 0; j < n; j++) rk[j] *= d;
        for (long i = 0; i < n; i++) {
            double *ri = a + i * n, f = ri[k];
            if (i == k || f == 0.0) continue;
            _Pragma("omp simd")
            for (long j = 0; j < n; j++) ri[j] -= f * rk[j];
            ri[k] = 0.0 - f * rk[k];
        }
    }
    for (long j = n - 1; j >= 0; j--) {
        long p = piv[j];
        if (p != j) for (long r = 0; r < n; r++) { double t = a[r * n + j]; a[r * n + j] = a[r * n + p]; a[r * n + p] = t; }
    }
    return 0;
}

/* Dot products of rows: C[i·ci + j·cj] = Σ_t A[i·lda + t] B[j·ldb + t] (+ the old C when accumulate) for
 * i < na, j < nbr, t < k.  A step's products are short (k is tens to a hundred) and each alone would wait
 * on its one running sum; here a block of rows of A meets a block of rows of B in one pass over t (4 × 2
 * blocks, or 1 × 8 when A is one row), so eight sums are in flight and every load serves several of them.
 * With identical cars the shared car matrix is B and the cars' input vectors are the rows of A. */
static void dots(const double *restrict A, long lda, long na, const double *restrict B, long ldb, long nbr, long k,
                 double *restrict C, long ci, long cj, int accumulate) {
    long i = 0;
    for (; i + 4 <= na; i += 4) {
        const double *a0 = A + i * lda, *a1 = a0 + lda, *a2 = a1 + lda, *a3 = a2 + lda;
        long j = 0;
        for (; j + 2 <= nbr; j += 2) {
            const double *b0 = B + j * ldb, *b1 = b0 + ldb;
            double s00 = 0.0, s01 = 0.0, s10 = 0.0, s11 = 0.0, s20 = 0.0, s21 = 0.0, s30 = 0.0, s31 = 0.0;
            _Pragma("omp simd reduction(+:s00,s01,s10,s11,s20,s21,s30,s31)")
            for (long t = 0; t < k; t++) {
                double x0 = b0[t], x1 = b1[t];
                s00 += a0[t] * x0; s01 += a0[t] * x1; s10 += a1[t] * x0; s11 += a1[t] * x1;
                s20 += a2[t] * x0; s21 += a2[t] * x1; s30 += a3[t] * x0; s31 += a3[t] * x1;
            }
            double s[8] = {s00, s01, s10, s11, s20, s21, s30, s31};
            for (long q = 0; q < 4; q++) for (long r = 0; r < 2; r++) {
                double *d = C + (i + q) * ci + (j + r) * cj;
                *d = accumulate ? *d + s[2 * q + r] : s[2 * q + r];
            }
        }
        for (; j < nbr; j++) {
            const double *b0 = B + j * ldb;
            double s0 = 0.0, s1 = 0.0, s2 = 0.0, s3 = 0.0;
            _Pragma("omp simd reduction(+:s0,s1,s2,s3)")
            for (long t = 0; t < k; t++) { double x0 = b0[t]; s0 += a0[t] * x0; s1 += a1[t] * x0; s2 += a2[t] * x0; s3 += a3[t] * x0; }
            double s[4] = {s0, s1, s2, s3};
            for (long q = 0; q < 4; q++) { double *d = C + (i + q) * ci + j * cj; *d = accumulate ? *d + s[q] : s[q]; }
        }
    }
#ifdef VBI_ZMM
    /* one row of A: rows of B 8 at a time, a short block repeating its last row (its loads hit L1) */
    for (; i < na; i++) {
        const double *a0 = A + i * lda;
        for (long j = 0; j < nbr; j += 8) {
            long m = nbr - j < 8 ? nbr - j : 8;
            const double *b[8];
            for (long r = 0; r < 8; r++) b[r] = B + (j + (r < m ? r : m - 1)) * ldb;
            __m512d y = dot8(a0, b[0], b[1], b[2], b[3], b[4], b[5], b[6], b[7], k);
            double *d = C + i * ci + j * cj;
            if (cj == 1 && !accumulate) _mm512_mask_storeu_pd(d, (__mmask8)((1u << m) - 1), y);
            else {
                double s[8];
                _mm512_storeu_pd(s, y);
                for (long r = 0; r < m; r++) d[r * cj] = accumulate ? d[r * cj] + s[r] : s[r];
            }
        }
    }
#endif
    for (; i < na; i++) {
        const double *a0 = A + i * lda;
        long j = 0;
        for (; j + 8 <= nbr; j += 8) {
            const double *b0 = B + j * ldb, *b1 = b0 + ldb, *b2 = b1 + ldb, *b3 = b2 + ldb;
            const double *b4 = b3 + ldb, *b5 = b4 + ldb, *b6 = b5 + ldb, *b7 = b6 + ldb;
            double s0 = 0.0, s1 = 0.0, s2 = 0.0, s3 = 0.0, s4 = 0.0, s5 = 0.0, s6 = 0.0, s7 = 0.0;
            _Pragma("omp simd reduction(+:s0,s1,s2,s3,s4,s5,s6,s7)")
            for (long t = 0; t < k; t++) {
                double x = a0[t];
                s0 += b0[t] * x; s1 += b1[t] * x; s2 += b2[t] * x; s3 += b3[t] * x;
                s4 += b4[t] * x; s5 += b5[t] * x; s6 += b6[t] * x; s7 += b7[t] * x;
            }
            double s[8] = {s0, s1, s2, s3, s4, s5, s6, s7};
            for (long r = 0; r < 8; r++) { double *d = C + i * ci + (j + r) * cj; *d = accumulate ? *d + s[r] : s[r]; }
        }
        for (; j + 4 <= nbr; j += 4) {
            const double *b0 = B + j * ldb, *b1 = b0 + ldb, *b2 = b1 + ldb, *b3 = b2 + ldb;
            double s0 = 0.0, s1 = 0.0, s2 = 0.0, s3 = 0.0;
            _Pragma("omp simd reduction(+:s0,s1,s2,s3)")
            for (long t = 0; t < k; t++) { double x = a0[t]; s0 += b0[t] * x; s1 += b1[t] * x; s2 += b2[t] * x; s3 += b3[t] * x; }
            double s[4] = {s0, s1, s2, s3};
            for (long r = 0; r < 4; r++) { double *d = C + i * ci + (j + r) * cj; *d = accumulate ? *d + s[r] : s[r]; }
        }
        if (j < nbr) {
            /* the last one to three rows in one pass (a missing row repeats the one before): alone, each of these
             * sums would be a chain of k / width dependent multiply–adds (a bridge's three stations, S⁻¹'s last two) */
            long m = nbr - j;
            const double *b0 = B + j * ldb, *b1 = m > 1 ? b0 + ldb : b0, *b2 = m > 2 ? b1 + ldb : b1;
            double s0 = 0.0, s1 = 0.0, s2 = 0.0;
            _Pragma("omp simd reduction(+:s0,s1,s2)")
            for (long t = 0; t < k; t++) { double x = a0[t]; s0 += b0[t] * x; s1 += b1[t] * x; s2 += b2[t] * x; }
            double s[3] = {s0, s1, s2};
            for (long r = 0; r < m; r++) { double *d = C + i * ci + (j + r) * cj; *d = accumulate ? *d + s[r] : s[r]; }
        }
    }
}

/* y = X b (X: (n, n) row-major, y and b distinct) */
static void inv_apply(const double *restrict x, long n, const double *restrict b, double *restrict y) {
    dots(b, n, 1, x, n, n, n, y, 0, 1, 0);
}

/* The runs of consecutive on-bridge interface rows within one car (a wheelset's three rows are on or off
 * together; a car on the bridge is one run): run[2 m], run[2 m + 1] = first row, end.  Returns their number. */
static long bridge_runs(const vbi_ctx *c, long *run) {
    long nrows = c->nc * c->nw, m = 0;
    for (long k = 0; k < nrows; k++) {
        if (!c->on_bridge[k]) continue;
        if (m > 0 && run[2 * m - 1] == 3 * k && k % c->nw != 0) run[2 * m - 1] = 3 * k + 3;
        else { run[2 * m] = 3 * k; run[2 * m + 1] = 3 * k + 3; m++; }
    }
    return m;
}

/* The irregularity table's values (z, roll, y) × (s, s', s'') at fractional index t: rows i and i + 1 of the
 * table itself, as the mode tables are read (the same numbers as its stored differences give, half the
 * memory swept: each sample of a batch walks a table of its own); past the end its last row (the numpy step
 * clamps so) */
static void track_row(const vbi_ctx *c, double t, double g[9]) {
    if (t < 0.0) t = 0.0;
    if (t < (double)(c->track_n + 1)) gather_rows(c->track_base, 9, t, g);
    else memcpy(g, c->track_base + (c->track_n + 1) * 9, sizeof(double) * 9);
}

/* Wheelset row k's track state from its table values g, by the chain rule for a wheel at `speed` with `accel`
 * (without acceleration the numpy path scales by (1, V, V²), hence the two branches) */
static void track_write(vbi_ctx *c, long k, const double *g, double speed, double accel) {
    for (long comp = 0; comp < 3; comp++) {
        double *dst = c->track + (k * 3 + comp) * 3;
        double g0 = g[comp * 3], g1 = g[comp * 3 + 1], g2 = g[comp * 3 + 2];
        dst[0] = g0;
        if (accel != 0.0) { dst[2] = g2 * (speed * speed) + accel * g1; dst[1] = g1 * speed; }
        else { dst[1] = g1 * speed; dst[2] = g2 * (speed * speed); }
    }
}

/* The track state of wheelset row k at x from the scenario's own irregularity table: (z, roll, y) ×
 * (value, d/dt, d²/dt²) (Stepper._track_state) */
static void track_at(vbi_ctx *c, long k, double x, double speed, double accel) {
    double g[9];
    track_row(c, x * c->track_scale + c->track_offset, g);
    track_write(c, k, g, speed, accel);
}

/* How far ahead of a wheel the kinematics asks the memory for its next table rows, s of travel.  A train
 * has dozens of wheelsets, each walking its own rows through tables far larger than the caches: more
 * streams than the hardware prefetcher follows, so without a hint every new row is a wait on memory.
 * Only a hint: any value gives the same numbers. */
#define VBI_LOOKAHEAD_S 0.002

/* Ask for `bytes` from p into the caches (a hint; no effect on the results) */
static void prefetch_bytes(const void *p, long bytes) {
    const char *q = (const char *)p;
    for (long off = 0; off < bytes; off += 64) __builtin_prefetch(q + off, 0, 3);
}

/* The row of the three mode tables a wheel at x (table index tk) reaches next */
static void prefetch_mode_rows(const vbi_ctx *c, double x, double speed, double tk) {
    long nb = c->nb;
    double ta = (x + speed * VBI_LOOKAHEAD_S) * c->mode_scale + c->mode_offset;
    if (ta > tk + 1.0 && ta > 0.0 && ta < (double)(c->mode_n + 1)) {
        long row = (long)ta + 1;
        prefetch_bytes(c->mode_base + row * 3 * nb, sizeof(double) * 3 * nb);
        prefetch_bytes(c->mode_d1_base + row * 3 * nb, sizeof(double) * 3 * nb);
        prefetch_bytes(c->mode_d2_base + row * 3 * nb, sizeof(double) * 3 * nb);
    }
}

/* The rows of the irregularity table a wheel at x reaches next */
static void prefetch_track_row(const vbi_ctx *c, double x, double speed) {
    double ta = (x + speed * VBI_LOOKAHEAD_S) * c->track_scale + c->track_offset;
    if (ta > 0.0 && ta < (double)(c->track_n + 1)) {
        long row = (long)ta;
        prefetch_bytes(c->track_base + row * 9, sizeof(double) * 18);
    }
}

/* The modes each interface component (z, roll, y) reaches, as one run [lo, hi): from the first to the last mode
 * with its bit in mode_support (vbi_core.system.mode_support).  The stepper holds each support pattern's modes
 * side by side (vbi_core.stepper.mode_order), so on a symmetric deck the run is exactly the modes that reach the
 * component (paper-2014: z the 31 in-plane modes, roll and y the 39 out-of-plane ones); any modes inside it
 * without the bit have exactly zero entries there.  A product over a component's rows then runs over its run
 * only: the table rows' other entries are zero, and so stay Φ's (every writer writes zero or the run).
 * Without mode_support (the standalone FMU): every mode. */
typedef struct { long lo[3], hi[3]; } mode_runs;

static mode_runs runs_of(const vbi_ctx *c) {
    mode_runs r;
    long nb = c->nb;
    for (int k = 0; k < 3; k++) { r.lo[k] = c->mode_support ? nb : 0; r.hi[k] = c->mode_support ? 0 : nb; }
    if (c->mode_support)
        for (long n = 0; n < nb; n++)
            for (int k = 0; k < 3; k++)
                if ((c->mode_support[n] >> k) & 1) { if (n < r.lo[k]) r.lo[k] = n; r.hi[k] = n + 1; }
    for (int k = 0; k < 3; k++) if (r.hi[k] < r.lo[k]) r.lo[k] = r.hi[k] = 0;
    return r;
}

/* Two wheelsets' three rows of Φ at fractional table indices ta, tb into da, db (as gather_rows), and while
 * they are in registers the rows' dot products with the bridge's q, v, a of the last step into psa, psb
 * (3 × 3 each).  Two at once: each load of q, v, a serves both (the pass is bound by its loads); a lone
 * wheelset passes itself twice, its second copy into scratch. */
static void gather_state2(const vbi_ctx *c, const mode_runs *mr, double ta, double tb, double *restrict da,
                          double *restrict db, double *restrict psa, double *restrict psb) {
    long nb = c->nb, nvf = c->nc * c->nf, ntot = nvf + nb, ia = (long)ta, ib = (long)tb;
    double fa = ta - (double)ia, fb = tb - (double)ib;
    const double *qn = c->state + nvf, *vn = qn + ntot, *an = vn + ntot;
    const double *ba = c->mode_base + ia * 3 * nb, *ea = ba + 3 * nb;
    const double *bb = c->mode_base + ib * 3 * nb, *eb = bb + 3 * nb;
#ifdef VBI_ZMM
    /* each component over its run of modes: each load of q, v, a serves its 6 sums */
    {
        __m512d s[18];
        for (int j = 0; j < 18; j++) s[j] = _mm512_setzero_pd();
        __m512d vfa = _mm512_set1_pd(fa), vfb = _mm512_set1_pd(fb);
        for (int comp = 0; comp < 3; comp++)
            for (long n = mr->lo[comp], hi = mr->hi[comp]; n < hi; n += 8) {
                __mmask8 m = hi - n >= 8 ? 0xff : tail_mask(hi - n);
                __m512d q = _mm512_maskz_loadu_pd(m, qn + n), v = _mm512_maskz_loadu_pd(m, vn + n);
                __m512d a = _mm512_maskz_loadu_pd(m, an + n);
                long o = comp * nb + n;
                __m512d b0 = _mm512_maskz_loadu_pd(m, ba + o), b1 = _mm512_maskz_loadu_pd(m, bb + o);
                __m512d pa = _mm512_fmadd_pd(_mm512_sub_pd(_mm512_maskz_loadu_pd(m, ea + o), b0), vfa, b0);
                __m512d pb = _mm512_fmadd_pd(_mm512_sub_pd(_mm512_maskz_loadu_pd(m, eb + o), b1), vfb, b1);
                _mm512_mask_storeu_pd(da + o, m, pa); _mm512_mask_storeu_pd(db + o, m, pb);
                s[3 * comp] = _mm512_fmadd_pd(pa, q, s[3 * comp]);
                s[3 * comp + 1] = _mm512_fmadd_pd(pa, v, s[3 * comp + 1]);
                s[3 * comp + 2] = _mm512_fmadd_pd(pa, a, s[3 * comp + 2]);
                s[9 + 3 * comp] = _mm512_fmadd_pd(pb, q, s[9 + 3 * comp]);
                s[10 + 3 * comp] = _mm512_fmadd_pd(pb, v, s[10 + 3 * comp]);
                s[11 + 3 * comp] = _mm512_fmadd_pd(pb, a, s[11 + 3 * comp]);
            }
        _mm512_storeu_pd(psa, hsum8(s[0], s[1], s[2], s[3], s[4], s[5], s[6], s[7]));
        psa[8] = _mm512_reduce_add_pd(s[8]);
        _mm512_storeu_pd(psb, hsum8(s[9], s[10], s[11], s[12], s[13], s[14], s[15], s[16]));
        psb[8] = _mm512_reduce_add_pd(s[17]);
        return;
    }
#endif
    for (long comp = 0; comp < 3; comp++) {
        const double *bac = ba + comp * nb, *eac = ea + comp * nb, *bbc = bb + comp * nb, *ebc = eb + comp * nb;
        double *dac = da + comp * nb, *dbc = db + comp * nb;
        double sa0 = 0.0, sa1 = 0.0, sa2 = 0.0, sb0 = 0.0, sb1 = 0.0, sb2 = 0.0;
        _Pragma("omp simd reduction(+:sa0,sa1,sa2,sb0,sb1,sb2)")
        for (long n = mr->lo[comp]; n < mr->hi[comp]; n++) {
            double q = qn[n], v = vn[n], a = an[n];
            double pa = (eac[n] - bac[n]) * fa + bac[n], pb = (ebc[n] - bbc[n]) * fb + bbc[n];
            dac[n] = pa; sa0 += pa * q; sa1 += pa * v; sa2 += pa * a;
            dbc[n] = pb; sb0 += pb * q; sb1 += pb * v; sb2 += pb * a;
        }
        psa[comp * 3] = sa0; psa[comp * 3 + 1] = sa1; psa[comp * 3 + 2] = sa2;
        psb[comp * 3] = sb0; psb[comp * 3 + 1] = sb1; psb[comp * 3 + 2] = sb2;
    }
}

/* The convective terms of two wheelsets at fractional table indices ta, tb (the wheel moves over the deflected
 * deck): Φ' and Φ'' interpolated and dotted with the bridge's q, v in one pass, without storing them, and added
 * into their track state ga, gb (3 × 3 each; gb NULL: a lone wheelset, passed twice).  Two at once as
 * gather_state2. */
static void convective2(const vbi_ctx *c, const mode_runs *mr, double ta, double tb, double speed, double accel,
                        double *ga, double *gb) {
    long nb = c->nb, nvf = c->nc * c->nf, ntot = nvf + nb, ia = (long)ta, ib = (long)tb;
    double fa = ta - (double)ia, fb = tb - (double)ib;
    const double *qn = c->state + nvf, *vn = qn + ntot; /* bridge q, v of the last step */
    /* rows i and i + 1 of the tables themselves rather than a row of stored differences:
     * the same numbers (the differences are formed the same way), half the memory swept */
    const double *a1 = c->mode_d1_base + ia * 3 * nb, *a2 = c->mode_d2_base + ia * 3 * nb;
    const double *b1 = c->mode_d1_base + ib * 3 * nb, *b2 = c->mode_d2_base + ib * 3 * nb;
#ifdef VBI_ZMM
    for (long comp = 0; comp < 3; comp++) {
        const double *pa1 = a1 + comp * nb, *pa1e = pa1 + 3 * nb, *pa2 = a2 + comp * nb, *pa2e = pa2 + 3 * nb;
        const double *pb1 = b1 + comp * nb, *pb1e = pb1 + 3 * nb, *pb2 = b2 + comp * nb, *pb2e = pb2 + 3 * nb;
        __m512d s[12];
        for (int j = 0; j < 12; j++) s[j] = _mm512_setzero_pd();
        for (long n = mr->lo[comp], hi = mr->hi[comp]; n < hi; n += 8) {
            __mmask8 m = hi - n >= 8 ? 0xff : tail_mask(hi - n);
            __m512d x = _mm512_maskz_loadu_pd(m, qn + n), y = _mm512_maskz_loadu_pd(m, vn + n);
            __m512d r;
            r = _mm512_maskz_loadu_pd(m, pa1 + n); s[0] = _mm512_fmadd_pd(r, x, s[0]); s[2] = _mm512_fmadd_pd(r, y, s[2]);
            r = _mm512_maskz_loadu_pd(m, pa1e + n); s[1] = _mm512_fmadd_pd(r, x, s[1]); s[3] = _mm512_fmadd_pd(r, y, s[3]);
            s[4] = _mm512_fmadd_pd(_mm512_maskz_loadu_pd(m, pa2 + n), x, s[4]);
            s[5] = _mm512_fmadd_pd(_mm512_maskz_loadu_pd(m, pa2e + n), x, s[5]);
            r = _mm512_maskz_loadu_pd(m, pb1 + n); s[6] = _mm512_fmadd_pd(r, x, s[6]); s[8] = _mm512_fmadd_pd(r, y, s[8]);
            r = _mm512_maskz_loadu_pd(m, pb1e + n); s[7] = _mm512_fmadd_pd(r, x, s[7]); s[9] = _mm512_fmadd_pd(r, y, s[9]);
            s[10] = _mm512_fmadd_pd(_mm512_maskz_loadu_pd(m, pb2 + n), x, s[10]);
            s[11] = _mm512_fmadd_pd(_mm512_maskz_loadu_pd(m, pb2e + n), x, s[11]);
        }
        double h[16];
        _mm512_storeu_pd(h, hsum8(s[0], s[1], s[2], s[3], s[4], s[5], s[6], s[7]));
        _mm512_storeu_pd(h + 8, hsum8(s[8], s[9], s[10], s[11], s[8], s[9], s[10], s[11]));
        /* h: a1q a1qe a1v a1ve a2q a2qe b1q b1qe | b1v b1ve b2q b2qe */
        double s1q = h[0] + fa * (h[1] - h[0]), s1v = h[2] + fa * (h[3] - h[2]), s2q = h[4] + fa * (h[5] - h[4]);
        double *dst = ga + comp * 3;
        dst[1] += speed * s1q;
        dst[2] += 2.0 * speed * s1v + speed * speed * s2q + accel * s1q;
        if (!gb) continue;
        s1q = h[6] + fb * (h[7] - h[6]); s1v = h[8] + fb * (h[9] - h[8]); s2q = h[10] + fb * (h[11] - h[10]);
        dst = gb + comp * 3;
        dst[1] += speed * s1q;
        dst[2] += 2.0 * speed * s1v + speed * speed * s2q + accel * s1q;
    }
    return;
#endif
    for (long comp = 0; comp < 3; comp++) {
        const double *pa1 = a1 + comp * nb, *pa1e = pa1 + 3 * nb, *pa2 = a2 + comp * nb, *pa2e = pa2 + 3 * nb;
        const double *pb1 = b1 + comp * nb, *pb1e = pb1 + 3 * nb, *pb2 = b2 + comp * nb, *pb2e = pb2 + 3 * nb;
        /* the dots with both rows, interpolated after: more sums in flight than rows */
        double a1q = 0.0, a1qe = 0.0, a1v = 0.0, a1ve = 0.0, a2q = 0.0, a2qe = 0.0;
        double b1q = 0.0, b1qe = 0.0, b1v = 0.0, b1ve = 0.0, b2q = 0.0, b2qe = 0.0;
        _Pragma("omp simd reduction(+:a1q,a1qe,a1v,a1ve,a2q,a2qe,b1q,b1qe,b1v,b1ve,b2q,b2qe)")
        for (long n = mr->lo[comp]; n < mr->hi[comp]; n++) {
            double x = qn[n], y = vn[n];
            a1q += pa1[n] * x; a1qe += pa1e[n] * x; a1v += pa1[n] * y; a1ve += pa1e[n] * y;
            a2q += pa2[n] * x; a2qe += pa2e[n] * x;
            b1q += pb1[n] * x; b1qe += pb1e[n] * x; b1v += pb1[n] * y; b1ve += pb1e[n] * y;
            b2q += pb2[n] * x; b2qe += pb2e[n] * x;
        }
        double s1q = a1q + fa * (a1qe - a1q), s1v = a1v + fa * (a1ve - a1v), s2q = a2q + fa * (a2qe - a2q);
        double *dst = ga + comp * 3;
        dst[1] += speed * s1q;
        dst[2] += 2.0 * speed * s1v + speed * speed * s2q + accel * s1q;
        if (!gb) continue;
        s1q = b1q + fb * (b1qe - b1q); s1v = b1v + fb * (b1ve - b1v); s2q = b2q + fb * (b2qe - b2q);
        dst = gb + comp * 3;
        dst[1] += speed * s1q;
        dst[2] += 2.0 * speed * s1v + speed * speed * s2q + accel * s1q;
    }
}

/* The same dot products for rows of Φ already gathered (a lockstep batch's shared rows) */
static void phi_state_rows(const vbi_ctx *c, const mode_runs *mr, const double *rows, double *ps) {
    long nb = c->nb, nvf = c->nc * c->nf, ntot = nvf + nb;
    const double *qn = c->state + nvf, *vn = qn + ntot, *an = vn + ntot;
    for (long comp = 0; comp < 3; comp++) {
        const double *p = rows + comp * nb; double s0 = 0.0, s1 = 0.0, s2 = 0.0;
        _Pragma("omp simd reduction(+:s0,s1,s2)")
        for (long n = mr->lo[comp]; n < mr->hi[comp]; n++) { s0 += p[n] * qn[n]; s1 += p[n] * vn[n]; s2 += p[n] * an[n]; }
        ps[comp * 3] = s0; ps[comp * 3 + 1] = s1; ps[comp * 3 + 2] = s2;
    }
}

/* Kinematics at the new position: mode shapes (unless gather_modes is 0: a lockstep
 * batch shares them, and on_bridge, with its first sample), the bridge interface state Φ [q v a] of the
 * last step (phi_state, for vbi_solve) and (unless external) the track state. */
static void kinematics(vbi_ctx *c, const mode_runs *mr, double position, double speed, double accel,
                       int external_track, int gather_modes) {
    long nrows = c->nc * c->nw, nb = c->nb;
    /* the on-bridge wheelsets and their table indices, for the passes that take two at a time */
    long on_k[nrows + 1]; double on_t[nrows + 1]; long non = 0;
    for (long k = 0; k < nrows; k++) {
        double x = position + c->offsets[k];
        long on = c->on_bridge[k];
        double tk = x * c->mode_scale + c->mode_offset;
        if (gather_modes) {
            /* off the bridge the tables' padding rows are zero: skip the gather and every product with them */
            on = tk > 0.0 && tk < (double)(c->mode_n + 1);
            c->on_bridge[k] = on;
            if (!on) memset(c->phi + k * 3 * nb, 0, sizeof(double) * 3 * nb);
            prefetch_mode_rows(c, x, speed, tk);
        }
        if (!on) for (long j = 0; j < 9; j++) c->phi_state[k * 9 + j] = 0.0;
        else if (!gather_modes) phi_state_rows(c, mr, c->phi + k * 3 * nb, c->phi_state + k * 9);
        if (!external_track) {
            track_at(c, k, x, speed, accel);
            prefetch_track_row(c, x, speed);
        }
        if (!on) continue;
        if (tk < 0.0) tk = 0.0;
        if (tk > (double)(c->mode_n + 1)) tk = (double)(c->mode_n + 1);
        on_k[non] = k; on_t[non] = tk; non++;
    }
    double scratch[3 * nb + 9];
    for (long m = 0; m < non; m += 2) {
        long ka = on_k[m], kb = m + 1 < non ? on_k[m + 1] : -1;
        double ta = on_t[m], tb = kb >= 0 ? on_t[m + 1] : ta;
        if (gather_modes)
            gather_state2(c, mr, ta, tb, c->phi + ka * 3 * nb, kb >= 0 ? c->phi + kb * 3 * nb : scratch,
                          c->phi_state + ka * 9, kb >= 0 ? c->phi_state + kb * 9 : scratch + 3 * nb);
        convective2(c, mr, ta, tb, speed, accel, c->track + ka * 9, kb >= 0 ? c->track + kb * 9 : NULL);
    }
}

void vbi_kinematics(vbi_ctx *c, double position, double speed, double accel, int external_track) {
    mode_runs mr = runs_of(c);
    kinematics(c, &mr, position, speed, accel, external_track, 1);
}

/* a·b + c, fused where the target has a fast fma (C99's FP_FAST_FMA: the x86-64-v3 and v4 builds), else as
 * written (the kernel is compiled with -std=c99, which does not contract a·b + c by itself) */
#ifdef FP_FAST_FMA
#define MADD(a, b, c) fma((a), (b), (c))
#else
#define MADD(a, b, c) ((a) * (b) + (c))
#endif

static void mm8(long m, const long *il, long kn, const long *kl, const double *A, long ars, long acs, const double *B,
                long ldb, double *C, long ldc, long width);

/* C[i][0..w) = Σ_k A(i, k) B[k][0..w) for rows i (il[i] if il) and k (kl[k]) as mm8, for any width w:
 * register blocks on the first w − w mod 8 columns, then once more on the last 8, which overlap the first
 * part: the overlapped columns are reset to zero and summed again in the same order, to the same numbers.
 * Narrower than 8: plain loops.  (mm4, 4 columns a block, was slower in the v3 and baseline builds.) */
static void mm_rows(long m, const long *il, long kn, const long *kl, const double *A, long ars, long acs,
                    const double *B, long ldb, double *C, long ldc, long w) {
    const long pw = 8;
    for (long i = 0; i < m; i++) memset(C + (il ? il[i] : i) * ldc, 0, sizeof(double) * (size_t)w);
    if (w < pw) {
        for (long i = 0; i < m; i++) {
            long r = il ? il[i] : i;
            double *cr = C + r * ldc;
            for (long kk = 0; kk < kn; kk++) {
                long k = kl[kk];
                double e = A[r * ars + k * acs];
                const double *b = B + k * ldb;
                for (long j = 0; j < w; j++) cr[j] = MADD(e, b[j], cr[j]);
            }
        }
        return;
    }
    long wp = w - w % pw;
    mm8(m, il, kn, kl, A, ars, acs, B, ldb, C, ldc, wp);
    if (wp == w) return;
    for (long i = 0; i < m; i++) memset(C + (il ? il[i] : i) * ldc + w - pw, 0, sizeof(double) * (size_t)(wp - (w - pw)));
    mm8(m, il, kn, kl, A, ars, acs, B + w - pw, ldb, C + w - pw, ldc, pw);
}

/* S = Λ + Σ Φᵀ D Φ, inverted into c->s_inv: after a refresh it holds S⁻¹ (row-major; the buffer keeps
 * its name from the LU factors it once held) and c->piv the row pivots of the elimination that formed it
 * (in 0..N−1, as before; a step no longer reads them).  Returns 0, or the failing column + 1.
 * Both products are register-blocked (mm_rows) over the on-bridge interface rows only, which the other
 * rows' zero Φ would add nothing to: E = D Φ car by car (D's zeros included: a dense 12 × 12 block
 * in registers beats skipping them), then S = Φᵀ E with Φ's elements broadcast from its own rows
 * (no transposed copies). */
long vbi_refresh(vbi_ctx *c) {
    long nb = c->nb, ni = c->ni, nrow = c->nc * ni;
    double *s = c->s_inv;
    double *e = c->tmp; /* (c i, N): E = D Φ, its on-bridge rows */
    long on[nrow > 0 ? nrow : 1], non = 0;
    for (long r = 0; r < nrow; r++) if (c->on_bridge[r / 3]) on[non++] = r;
    for (long q = 0; q < non;) {
        long car = on[q] / ni, q1 = q;
        while (q1 < non && on[q1] / ni == car) q1++;
        long loc[q1 - q]; /* the car's on-bridge rows, within the car */
        for (long t = q; t < q1; t++) loc[t - q] = on[t] - car * ni;
        mm_rows(q1 - q, loc, q1 - q, loc, c->d_ii + car * c->d_stride, ni, 1, c->phi + car * ni * nb, nb,
                e + car * ni * nb, nb, nb);
        q = q1;
    }
#if defined(__AVX__)
    if (non) mm_rows(nb, 0, non, on, c->phi, 1, nb, e, nb, s, nb, nb);
    else memset(s, 0, sizeof(double) * (size_t)(nb * nb));
#else
    /* the baseline build (16 SSE registers: mm8's blocks spill, 1.5x the time of these dots, measured): dot
     * products of the columns of Φ and E, both transposed first (N × on rows), so that each element of S is
     * one contiguous dot and a block of them shares loads */
    double *pt = non ? malloc(sizeof(double) * (size_t)(2 * nb * non)) : NULL;
    if (pt) {
        double *et = pt + nb * non;
        long q = 0;
        for (long r = 0; r < nrow; r++) {
            if (!c->on_bridge[r / 3]) continue;
            const double *pr = c->phi + r * nb, *er = e + r * nb;
            for (long n = 0; n < nb; n++) { pt[n * non + q] = pr[n]; et[n * non + q] = er[n]; }
            q++;
        }
        dots(pt, non, nb, et, non, nb, non, s, nb, 1, 0);
        free(pt);
    } else {
        /* the train off the bridge (S = Λ), or no memory for the copies: row by row */
        for (long n = 0; n < nb; n++) {
            double *sn = s + n * nb;
            for (long m = 0; m < nb; m++) sn[m] = 0.0;
            for (long q = 0; q < non; q++) {
                double p = c->phi[on[q] * nb + n];
                if (p == 0.0) continue;
                const double *er = e + on[q] * nb;
                for (long m = 0; m < nb; m++) sn[m] += p * er[m];
            }
        }
    }
#endif
    for (long n = 0; n < nb; n++) s[n * nb + n] += c->bridge_diag[n];
    return gj_invert(s, nb, c->piv);
}

/* defined with the lockstep batch's products below */
static inline void sparse_rows(const long *ptr, long nrows, const long *col, const double *val, const double *restrict X,
                               long ldx, double *restrict Y, long ldy, const long pw);
static void mm8d(long m, const long *il, long kn, const long *kl, const double *A, long ars, long acs, const double *B,
                 long ldb, double *C, long ldc, long width);
static void mm4d(long m, const long *il, long kn, const long *kl, const double *A, long ars, long acs, const double *B,
                 long ldb, double *C, long ldc, long width);

/* Rows 0..k of n cars' vectors (X[car ldx + j]) as a panel of pw lanes, xt[j pw + lane], the lanes past n zero.
 * A full panel column by column: each row of xt one contiguous store (car by car, every entry was a store of its
 * own, and the stores were what the transposition waited on: half its time, measured). */
static void cars_panel(const double *X, long ldx, long k, long n, long pw, double *restrict xt) {
    if (n == pw) {
        for (long j = 0; j < k; j++)
            for (long t = 0; t < pw; t++) xt[j * pw + t] = X[t * ldx + j];
        return;
    }
    for (long t = 0; t < pw; t++)
        if (t < n) for (long j = 0; j < k; j++) xt[j * pw + t] = X[t * ldx + j];
        else for (long j = 0; j < k; j++) xt[j * pw + t] = 0.0;
}

/* The factored car product of one car's matrices for a panel of `width` lanes (pw, 4 or 8, at a time):
 * O[a][lane] = K(a, lane) + (a < f ? X[a][lane] : Y[a][lane]) + Σ_j T[a][j] Y[j][lane], Y = B' X, that is
 * W X + w_const = [q_f; 0] + T (B' X) + w_const (vbi_core.system.CondensedSystem).  The lanes are a lockstep
 * batch's samples of one car (K the car's w_const for all) or one run's identical cars (K each car's);
 * K(a, lane) = k[a + lane k_lane] for the first nk lanes, 0 for the padding.  X (nin, ldx), Y and O (f + i, ldx). */
static void factored_panel(const vbi_ctx *c, const long *ptr, const double *T, const double *X, const double *k,
                           long k_lane, long nk, double *Y, double *O, long ldx, long width, long pw) {
    long nf = c->nf, rows = nf + c->ni;
    long j0 = 0;
    /* two panels of 8 a pass where there are: each entry of B (its column, its value) read once for 16 lanes */
    if (pw == 8) for (; j0 + 16 <= width; j0 += 16) sparse_rows(ptr, rows, c->cp_col, c->cp_val, X + j0, ldx, Y + j0, ldx, 16);
    for (; j0 < width; j0 += pw) {
        if (pw == 8) sparse_rows(ptr, rows, c->cp_col, c->cp_val, X + j0, ldx, Y + j0, ldx, 8);
        else sparse_rows(ptr, rows, c->cp_col, c->cp_val, X + j0, ldx, Y + j0, ldx, 4);
    }
    for (long a = 0; a < rows; a++)
        for (long t = 0; t < width; t++)
            O[a * ldx + t] = (t < nk ? k[a + t * k_lane] : 0.0) + (a < nf ? X[a * ldx + t] : Y[a * ldx + t]);
    (pw == 8 ? mm8d : mm4d)(rows, 0, nf, 0, T, nf, 1, Y, ldx, O, ldx, width);
}

/* outv = W w + w_const for identical cars (one B and T for all) as the lockstep batch forms it, with the cars in
 * place of the samples: w transposed into panels of pw cars, each of B's few entries multiplying a panel in
 * registers — a fifth of the multiply–adds of W itself */
static void factored_car_matvec(const vbi_ctx *c, const double *wv, double *outv) {
    long nc = c->nc, rows = c->nf + c->ni, nin = c->nin, pw = nc > 4 ? 8 : 4;
    double wt[nin * pw], y[rows * pw], o[rows * pw];
    for (long car0 = 0; car0 < nc; car0 += pw) {
        long n = nc - car0 < pw ? nc - car0 : pw;
        cars_panel(wv + car0 * nin, nin, nin, n, pw, wt);
        factored_panel(c, c->cp_ptr, c->t_solve, wt, c->w_const + car0 * c->wc_stride, c->wc_stride, n, y, o, pw, pw,
                       pw);
        for (long j = 0; j < n; j++)
            for (long a = 0; a < rows; a++) outv[(car0 + j) * rows + a] = o[a * pw + j];
    }
}

/* Y[car ldy + a] = Σ_j M[a ldm + j] X[car ldx + j] (+ the old Y when accumulate) for every car, a < m, j < k: dots'
 * product of the cars' vectors (rows of X) with one matrix M that identical cars share, formed as the factored
 * car products are, the cars side by side in panels (X transposed, a car per lane) so that each entry of M
 * multiplies a panel in registers.  For short products (k a dozen: G u, D u, W's z columns) a dot per element
 * spent its time summing across the lanes of its vector; here nothing is summed across lanes. */
static void cars_times(const vbi_ctx *c, const double *X, long ldx, long k, const double *M, long ldm, long m, double *Y,
                       long ldy, int accumulate) {
    long nc = c->nc, pw = nc > 4 ? 8 : 4;
    double xt[k * pw], o[m * pw];
    for (long car0 = 0; car0 < nc; car0 += pw) {
        long n = nc - car0 < pw ? nc - car0 : pw;
        const double *x0 = X + car0 * ldx;
        double *y0 = Y + car0 * ldy;
        cars_panel(x0, ldx, k, n, pw, xt);
        for (long a = 0; a < m; a++)
            for (long t = 0; t < pw; t++) o[a * pw + t] = accumulate && t < n ? y0[t * ldy + a] : 0.0;
        (pw == 8 ? mm8d : mm4d)(m, 0, k, 0, M, ldm, 1, xt, pw, o, pw, pw);
        for (long t = 0; t < n; t++)
            for (long a = 0; a < m; a++) y0[t * ldy + a] = o[a * pw + t];
    }
}

static void car_matvec(const vbi_ctx *c, const double *wv, double *outv) {
    long rows = c->nf + c->ni, nin = c->nin, nc = c->nc;
    if (c->cp_val && c->cp_stride == 0 && c->t_stride == 0) {
        factored_car_matvec(c, wv, outv);
        return;
    }
    if (c->w_stride == 0) /* identical cars: their input vectors side by side against the one shared matrix */
        dots(wv, nin, nc, c->w_matrix, nin, rows, nin, outv, rows, 1, 0);
    else
        for (long car = 0; car < nc; car++)
            dots(wv + car * nin, nin, 1, c->w_matrix + car * c->w_stride, nin, rows, nin, outv + car * rows, 0, 1, 0);
    for (long car = 0; car < nc; car++) {
        const double *k = c->w_const + car * c->wc_stride;
        double *o = outv + car * rows;
        for (long a = 0; a < rows; a++) o[a] += k[a];
    }
}

/* u = Φ q over rows a0..a1 of one run of interface rows (a0 a wheelset's first): each component's rows (every third)
 * over the component's run of modes */
static void phi_rows_times(vbi_ctx *c, const mode_runs *mr, long a0, long a1, const double *q) {
    long nb = c->nb;
    for (int comp = 0; comp < 3; comp++) {
        long lo = mr->lo[comp], k = mr->hi[comp] - lo;
        if (k > 0) dots(q + lo, nb, 1, c->phi + (a0 + comp) * nb + lo, 3 * nb, (a1 - a0) / 3, k, c->u + a0 + comp, 0, 3, 0);
        else for (long a = a0 + comp; a < a1; a += 3) c->u[a] = 0.0;
    }
}

/* u = Φ q over the on-bridge runs of interface rows, 0 elsewhere */
static void phi_times(vbi_ctx *c, const mode_runs *mr, const long *run, long nrun, const double *q) {
    memset(c->u, 0, sizeof(double) * c->nc * c->ni);
    for (long m = 0; m < nrun; m++) phi_rows_times(c, mr, run[2 * m], run[2 * m + 1], q);
}

/* u = Φ q; q_f = out_q − G u */
static void recover(vbi_ctx *c, const mode_runs *mr, const long *run, long nrun, const double *q, double *qf) {
    long ni = c->ni, nf = c->nf, rows = nf + ni;
    phi_times(c, mr, run, nrun, q);
    /* G u as blocks of products (the cars side by side against the one G of identical cars): each row of G alone
     * is a short dot (i long) waiting on its one sum */
    double gu[c->nc * nf];
    if (c->g_stride == 0) cars_times(c, c->u, ni, ni, c->g_fi, ni, nf, gu, nf, 0);
    else
        for (long car = 0; car < c->nc; car++)
            dots(c->u + car * ni, ni, 1, c->g_fi + car * c->g_stride, ni, nf, ni, gu + car * nf, 0, 1, 0);
    for (long car = 0; car < c->nc; car++) {
        const double *o = c->out + car * rows;
        for (long f = 0; f < nf; f++) qf[car * nf + f] = o[f] - gu[car * nf + f];
    }
}

/* rhs += Φᵀ v (v over all interface rows): each component's rows (every third of a run) over the component's run of
 * modes, four rows at a time so that rhs is loaded and stored once for four */
static void phi_t(const vbi_ctx *c, const mode_runs *mr, const long *run, long nrun, const double *v, double *restrict rhs) {
    long nb = c->nb;
#ifdef VBI_ZMM
    /* 24 elements of rhs held in registers over all the component's rows (loaded and stored once, not once per 4 rows) */
    for (int comp = 0; comp < 3; comp++)
        for (long n0 = mr->lo[comp], hi = mr->hi[comp]; n0 < hi; n0 += 24) {
            __mmask8 m[3];
            __m512d x[3];
            for (int q = 0; q < 3; q++) {
                long left = hi - n0 - 8 * q;
                m[q] = left >= 8 ? 0xff : left > 0 ? tail_mask(left) : 0;
                x[q] = _mm512_maskz_loadu_pd(m[q], rhs + n0 + 8 * q);
            }
            for (long r = 0; r < nrun; r++) {
                long a = run[2 * r] + comp, end = run[2 * r + 1];
                for (; a + 9 < end; a += 12) {
                    const double *p0 = c->phi + a * nb + n0, *p1 = p0 + 3 * nb, *p2 = p1 + 3 * nb, *p3 = p2 + 3 * nb;
                    __m512d s0 = _mm512_set1_pd(v[a]), s1 = _mm512_set1_pd(v[a + 3]);
                    __m512d s2 = _mm512_set1_pd(v[a + 6]), s3 = _mm512_set1_pd(v[a + 9]);
                    for (int q = 0; q < 3; q++) {
                        __m512d l = _mm512_fmadd_pd(_mm512_maskz_loadu_pd(m[q], p1 + 8 * q), s1,
                                                    _mm512_mul_pd(_mm512_maskz_loadu_pd(m[q], p0 + 8 * q), s0));
                        __m512d h = _mm512_fmadd_pd(_mm512_maskz_loadu_pd(m[q], p3 + 8 * q), s3,
                                                    _mm512_mul_pd(_mm512_maskz_loadu_pd(m[q], p2 + 8 * q), s2));
                        x[q] = _mm512_add_pd(x[q], _mm512_add_pd(l, h));
                    }
                }
                for (; a < end; a += 3) {
                    const double *p = c->phi + a * nb + n0;
                    __m512d sa = _mm512_set1_pd(v[a]);
                    for (int q = 0; q < 3; q++) x[q] = _mm512_fmadd_pd(_mm512_maskz_loadu_pd(m[q], p + 8 * q), sa, x[q]);
                }
            }
            for (int q = 0; q < 3; q++) _mm512_mask_storeu_pd(rhs + n0 + 8 * q, m[q], x[q]);
        }
    return;
#endif
    for (int comp = 0; comp < 3; comp++) {
        long lo = mr->lo[comp], hi = mr->hi[comp];
        for (long m = 0; m < nrun; m++) {
            long a = run[2 * m] + comp, end = run[2 * m + 1];
            for (; a + 9 < end; a += 12) {
                const double *p0 = c->phi + a * nb, *p1 = p0 + 3 * nb, *p2 = p1 + 3 * nb, *p3 = p2 + 3 * nb;
                double s0 = v[a], s1 = v[a + 3], s2 = v[a + 6], s3 = v[a + 9];
                _Pragma("omp simd")
                for (long n = lo; n < hi; n++) rhs[n] += (p0[n] * s0 + p1[n] * s1) + (p2[n] * s2 + p3[n] * s3);
            }
            for (; a < end; a += 3) {
                const double *p = c->phi + a * nb; double s = v[a];
                _Pragma("omp simd")
                for (long n = lo; n < hi; n++) rhs[n] += p[n] * s;
            }
        }
    }
}

/* Where the contact reads one sample's numbers: its trial q_f, the last step's q and v of the free
 * coordinates, u and Φ [q v a], each element i at [i · stride] (1 in a sample's own buffers; a lockstep
 * batch reads them from its panels, sample innermost, without copying them out) */
typedef struct {
    const double *qf, *zq, *zv, *u, *ps;
    long qf_stride, z_stride, u_stride, ps_stride;
} contact_view;

/* Evaluate the contact at the trial q_f (in qnew) and u; writes z and ci. Returns 0 or 3 (flange climb).
 * a0: Newmark's velocity gain; speed_floor: the creep law's lowest speed (CREEP_SPEED_FLOOR_M_S). */
static int contact_at(vbi_ctx *c, const contact_view *in, double a0, double speed, double speed_ref, int has_contact,
                      double speed_floor) {
    long nc = c->nc, nw = c->nw, nf = c->nf, ni = c->ni;
    const double *zq = in->zq, *zv = in->zv, *qf = in->qf, *uu = in->u, *ps = in->ps;
    long qs = in->qf_stride, zs = in->z_stride, us = in->u_stride, pss = in->ps_stride;
    int bad = 0; double worst = 0.0; long worst_k = -1;
    double inv = 0.0; int speed_terms = (speed != speed_ref);
    if (speed_terms) inv = 1.0 / (speed > speed_floor ? speed : speed_floor) - 1.0 / speed_ref;
    for (long car = 0; car < nc; car++) for (long k = 0; k < nw; k++) {
        long slot = car * nw + k;
        double *zz = c->z + slot * 4, *cc = c->ci + slot * 5;
        if (!has_contact) { zz[0] = zz[1] = zz[2] = zz[3] = 0.0; continue; }
        long iy = car * nf + 2 * k, iyaw = iy + 1;
        double qy = qf[iy * qs], qyaw = qf[iyaw * qs];
        double rate_y = a0 * (qy - zq[iy * zs]) - zv[iy * zs];
        double rate_yaw = a0 * (qyaw - zq[iyaw * zs]) - zv[iyaw * zs];
        long ry = car * ni + 3 * k + 2, rr = car * ni + 3 * k + 1;
        double u_y = uu[ry * us], u_roll = uu[rr * us];
        double y_track = u_y + c->track[ry * 3];
        double y_track_rate = a0 * (u_y - ps[ry * 3 * pss]) - ps[(ry * 3 + 1) * pss] + c->track[ry * 3 + 1];
        double roll_track = u_roll + c->track[rr * 3];
        double y_r = qy - y_track, y_r_rate = rate_y - y_track_rate;
        double m = c->mask[slot];
        if (m != 0.0 && fabs(y_r) > worst) { worst = fabs(y_r); worst_k = slot; }
        double t = (y_r - c->rem_y0) * c->rem_inv_dy;
        if (t < 0.0) t = 0.0;
        if (t > (double)(c->rem_n - 1)) t = (double)(c->rem_n - 1);
        long i = (long)t; double fr = t - (double)i;
        const double *b = c->rem_base + i * 4, *d = c->rem_diff + i * 4;
        double A = b[0] + fr * d[0], B = b[1] + fr * d[1], C = b[2] + fr * d[2], R = b[3] + fr * d[3];
        const double *co = c->rem_coef + slot * 6;
        double F = co[0] * A + co[1] * B + co[2] * C;
        double M = co[3] * A + co[4] * B + co[5] * C;
        F -= c->static_load[slot] * roll_track;
        if (speed_terms) {
            const double *sp = c->speed_coef + slot * 4;
            F += inv * (sp[0] * y_r_rate + sp[1] * rate_yaw);
            M += inv * (sp[2] * y_r_rate + sp[3] * rate_yaw);
        }
        if (m != 0.0) { zz[0] = F; zz[1] = M; zz[2] = R; zz[3] = c->roll1 * y_r_rate; }
        else { zz[0] = zz[1] = zz[2] = zz[3] = 0.0; }
        cc[0] = y_r; cc[1] = qyaw; cc[2] = y_r_rate; cc[3] = rate_yaw; cc[4] = roll_track;
    }
    if (worst > c->y_limit) { bad = 3; c->err_index = worst_k; c->err_value = c->ci[worst_k * 5]; }
    return bad;
}

/* The contact of a sample's own buffers: q_f in qf, the state, u and phi_state */
static int contact(vbi_ctx *c, const double *qf, double a0, double speed, double speed_ref, int has_contact,
                   double speed_floor) {
    const double *zq = c->state, *zv = c->state + (c->nc * c->nf + c->nb);
    contact_view in = {qf, zq, zv, c->u, c->phi_state, 1, 1, 1, 1};
    return contact_at(c, &in, a0, speed, speed_ref, has_contact, speed_floor);
}

/* T = r − D u for the on-bridge rows of car `car` (runs m0..m1, all of that car) into c->tmp */
static void interface_residual(vbi_ctx *c, long car, const long *run, long m0, long m1) {
    long ni = c->ni;
    const double *d = c->d_ii + car * c->d_stride, *uc = c->u + car * ni;
    for (long m = m0; m < m1; m++) {
        /* D u of the run's rows as one block of dot products (several sums in flight, u loaded once for them) */
        long a0 = run[2 * m], a1 = run[2 * m + 1];
        dots(uc, ni, 1, d + (a0 - car * ni) * ni, ni, a1 - a0, ni, c->tmp + a0, 0, 1, 0);
        for (long a = a0; a < a1; a++) c->tmp[a] = c->r[a] - c->tmp[a];
    }
}

/* The end of the runs m0.. that belong to the car of run m0 (bridge_runs never lets a run cross cars) */
static long car_runs_end(const vbi_ctx *c, const long *run, long nrun, long m0) {
    long car = run[2 * m0] / c->ni, m1 = m0;
    while (m1 < nrun && run[2 * m1] / c->ni == car) m1++;
    return m1;
}

/* u = Φ q, then res = Φᵀ (r − D u), car by car: the second product reads the car's rows of Φ
 * while the first has left them in L1 (one sweep of Φ through the caches instead of two) */
static void times_then_residual(vbi_ctx *c, const mode_runs *mr, const long *run, long nrun, const double *q,
                                double *res) {
    long nb = c->nb, ni = c->ni;
    memset(c->u, 0, sizeof(double) * c->nc * ni);
    for (long n = 0; n < nb; n++) res[n] = 0.0;
    for (long m0 = 0, m1; m0 < nrun; m0 = m1) {
        m1 = car_runs_end(c, run, nrun, m0);
        for (long m = m0; m < m1; m++) phi_rows_times(c, mr, run[2 * m], run[2 * m + 1], q);
        interface_residual(c, run[2 * m0] / ni, run, m0, m1);
        phi_t(c, mr, run + 2 * m0, m1 - m0, c->tmp, res);
    }
}

/* qb += S⁻¹ (res + h_b − Λ q_b): the step of a refinement, res = Φᵀ (r − D u) */
static void refine_apply(vbi_ctx *c, double *res) {
    long nb = c->nb;
    for (long n = 0; n < nb; n++) res[n] = res[n] + c->hb[n] - c->bridge_diag[n] * c->qb[n];
    inv_apply(c->s_inv, nb, res, c->dq);
    for (long n = 0; n < nb; n++) c->qb[n] += c->dq[n];
}

/* One refinement against the current S (needs u = Φ q_b):
 * q_b += S0⁻¹ (h_b − Λ q_b + Φᵀ (r − D u)) */
static void refine(vbi_ctx *c, const mode_runs *mr, const long *run, long nrun) {
    for (long m0 = 0, m1; m0 < nrun; m0 = m1) {
        m1 = car_runs_end(c, run, nrun, m0);
        interface_residual(c, run[2 * m0] / c->ni, run, m0, m1);
    }
    for (long n = 0; n < c->nb; n++) c->rhs[n] = 0.0;
    phi_t(c, mr, run, nrun, c->tmp, c->rhs);
    refine_apply(c, c->rhs);
}

/* One step after vbi_kinematics (and vbi_refresh when due).  Returns 0, 1 (diverged),
 * 3 (flange climb past the table).  On success the new state is in c->state_new (vbi_step and the time
 * loops have solve_into write it over the state instead, which saves a copy of the whole state a step).
 * The step's Newmark constants come with the condensed matrices (nm_update, nm_gain);
 * divergence_limit and speed_floor are vbi_core.constants' DIVERGENCE_LIMIT and
 * CREEP_SPEED_FLOOR_M_S. */
static int solve_into(vbi_ctx *c, const mode_runs *mr, double speed, double speed_ref, int has_contact,
                      double divergence_limit, double speed_floor, double *dst) {
    long nc = c->nc, nf = c->nf, ni = c->ni, nb = c->nb, nin = c->nin, rows = nf + ni;
    long nvf = nc * nf, ntot = nvf + nb;
    double a0 = c->nm_gain[1]; /* v_{n+1} = a0 (q_{n+1} - q_n) - v_n */
    const double *zb = c->state + nvf; /* row stride ntot */
    /* the on-bridge runs of interface rows: every product with Φ skips the rest (their rows are zero) */
    long nwheel = nc * c->nw;
    long run[2 * nwheel + 2];
    long nrun = bridge_runs(c, run);
    /* phi_state: Φ [q v a], from the kinematics */
    /* per-car input vector */
    long col_phi = 3 * nf, col_track = col_phi + 3 * ni, col_z = col_track + 3 * ni;
    for (long car = 0; car < nc; car++) {
        double *wv = c->w + car * nin;
        for (long k = 0; k < 3; k++) memcpy(wv + k * nf, c->state + k * ntot + car * nf, sizeof(double) * nf);
        memcpy(wv + col_phi, c->phi_state + car * ni * 3, sizeof(double) * ni * 3);
        memcpy(wv + col_track, c->track + car * ni * 3, sizeof(double) * ni * 3);
        memcpy(wv + col_z, c->z + car * c->nw * 4, sizeof(double) * c->nw * 4);
    }
    for (long n = 0; n < nb; n++)
        c->hb[n] = c->bridge_history[n] * zb[n] + c->bridge_history[nb + n] * zb[ntot + n] + c->bridge_history[2 * nb + n] * zb[2 * ntot + n];
    /* solve 1 */
    car_matvec(c, c->w, c->out);
    for (long car = 0; car < nc; car++) memcpy(c->r + car * ni, c->out + car * rows + nf, sizeof(double) * ni);
    memcpy(c->rhs, c->hb, sizeof(double) * nb);
    phi_t(c, mr, run, nrun, c->r, c->rhs);
    inv_apply(c->s_inv, nb, c->rhs, c->qb);
    times_then_residual(c, mr, run, nrun, c->qb, c->rhs); /* u = Φ q_b and the refinement's residual */
    refine_apply(c, c->rhs); /* S⁻¹ may be a few steps old */
    double *qf = c->qnew;
    recover(c, mr, run, nrun, c->qb, qf);
    /* one nonlinear iteration */
    if (has_contact) {
        int bad = contact(c, qf, a0, speed, speed_ref, 1, speed_floor);
        if (bad) return bad;
        /* the outputs' change with the remainder: W's z columns times z_new − z_old, the cars side by side */
        long nz = c->nw * 4;
        double dz[nc * nz];
        for (long car = 0; car < nc; car++)
            for (long j = 0; j < nz; j++) dz[car * nz + j] = c->z[car * nz + j] - c->w[car * nin + col_z + j];
        if (c->w_stride == 0)
            cars_times(c, dz, nz, nz, c->w_matrix + col_z, nin, rows, c->out, rows, 1);
        else
            for (long car = 0; car < nc; car++)
                dots(dz + car * nz, nz, 1, c->w_matrix + car * c->w_stride + col_z, nin, rows, nz, c->out + car * rows,
                     0, 1, 1);
        for (long car = 0; car < nc; car++) {
            memcpy(c->w + car * nin + col_z, c->z + car * nz, sizeof(double) * nz);
            memcpy(c->r + car * ni, c->out + car * rows + nf, sizeof(double) * ni);
        }
    }
    refine(c, mr, run, nrun);
    recover(c, mr, run, nrun, c->qb, qf);
    /* divergence: the largest |q_f| (any NaN counts as diverged) and a finite bridge */
    double big = 0.0, sumb = 0.0; int nan = 0;
    for (long j = 0; j < nvf; j++) { double v = fabs(qf[j]); nan |= v != v; big = v > big ? v : big; }
    for (long n = 0; n < nb; n++) sumb += c->qb[n];
    if (nan || !(big < divergence_limit) || !isfinite(sumb)) return 1;
    memcpy(qf + nvf, c->qb, sizeof(double) * nb);
    /* Newmark update, the three rows in one pass */
    const double *U = c->nm_update, *g = c->nm_gain;
    const double u00 = U[0], u01 = U[1], u02 = U[2], u10 = U[3], u11 = U[4], u12 = U[5];
    const double u20 = U[6], u21 = U[7], u22 = U[8], g0 = g[0], g1 = g[1], g2 = g[2];
    /* dst may be the state itself: element j is read before it is written, and nothing reads the old state after */
    const double *s0 = c->state, *s1 = c->state + ntot, *s2 = c->state + 2 * ntot;
    double *d0 = dst, *d1 = d0 + ntot, *d2 = d1 + ntot;
    const double *restrict qq = qf;
    /* element j reads only index j of the rows: the iterations are independent (said, since the rows may be
     * dst's and the compiler would otherwise not vectorise the loop) */
    _Pragma("omp simd")
    for (long j = 0; j < ntot; j++) {
        double x0 = s0[j], x1 = s1[j], x2 = s2[j], y = qq[j];
        d0[j] = u00 * x0 + u01 * x1 + u02 * x2 + g0 * y;
        d1[j] = u10 * x0 + u11 * x1 + u12 * x2 + g1 * y;
        d2[j] = u20 * x0 + u21 * x1 + u22 * x2 + g2 * y;
    }
    return 0;
}

int vbi_solve(vbi_ctx *c, double speed, double speed_ref, int has_contact, double divergence_limit,
              double speed_floor) {
    mode_runs mr = runs_of(c);
    return solve_into(c, &mr, speed, speed_ref, has_contact, divergence_limit, speed_floor, c->state_new);
}

/* A whole step in one call: kinematics, the refresh of S when asked, both solves,
 * and the new state copied into place.  Returns 0, 1 (diverged), 2 (singular S),
 * 3 (flange climb past the table). */
static int step_with(vbi_ctx *c, const mode_runs *mr, double position, double speed, double accel, int external_track,
                     int refresh, double speed_ref, int has_contact, double divergence_limit, double speed_floor) {
    kinematics(c, mr, position, speed, accel, external_track, 1);
    if (refresh && vbi_refresh(c) != 0) return 2;
    /* the new state straight into place: a failed step returns before the update, leaving the state as it was */
    return solve_into(c, mr, speed, speed_ref, has_contact, divergence_limit, speed_floor, c->state);
}

int vbi_step(vbi_ctx *c, double position, double speed, double accel, int external_track, int refresh,
             double speed_ref, int has_contact, double divergence_limit, double speed_floor) {
    mode_runs mr = runs_of(c);
    return step_with(c, &mr, position, speed, accel, external_track, refresh, speed_ref, has_contact, divergence_limit,
                     speed_floor);
}

/* sin and cos of x in one branch-free pass that `omp simd` vectorises (a libm call does not): x reduced by
 * π/2 in three parts (Cody–Waite; each n · part exact for |x| < 2^19 π/2), then fdlibm's minimax polynomials
 * on |r| ≤ π/4 (FreeBSD k_sin.c, k_cos.c), the quadrant selecting and signing them.  Measured against glibc
 * within 1 ulp for |x| < 100 and 2 ulp for |x| < 8e5 (a contact angle is under π/2); not for larger x. */
static inline void sincos_simd(double x, double *s_out, double *c_out) {
    const double inv_pio2 = 6.36619772367581382433e-01, round_shift = 6755399441055744.0; /* 1.5 · 2^52 */
    const double pio2_1 = 1.57079632673412561417e+00, pio2_2 = 6.07710050630396597660e-11;
    const double pio2_3 = 2.02226624879595063154e-21;
    double n = (x * inv_pio2 + round_shift) - round_shift; /* x · 2/π rounded to the nearest integer */
    double r = ((x - n * pio2_1) - n * pio2_2) - n * pio2_3;
    int quadrant = (int)n; /* int, not long: AVX2 converts vectors of doubles to 32-bit integers only */
    double z = r * r, w = z * z;
    double ps = 8.33333333332248946124e-03 + z * (-1.98412698298579493134e-04 + z * 2.75573137070700676789e-06)
                + z * w * (-2.50507602534068634195e-08 + z * 1.58969099521155010221e-10);
    double sin_r = r + (z * r) * (-1.66666666666666324348e-01 + z * ps);
    double pc = z * (4.16666666666666019037e-02 + z * (-1.38888888888741095749e-03 + z * 2.48015872894767294178e-05))
                + w * w * (-2.75573143513906633035e-07 + z * (2.08757232129817482790e-09 + z * -1.13596475577881948265e-11));
    double hz = 0.5 * z, one_hz = 1.0 - hz;
    double cos_r = one_hz + (((1.0 - one_hz) - hz) + z * pc); /* 1 − z/2 + z·pc, its rounding compensated */
    double s = (quadrant & 1) ? cos_r : sin_r, c = (quadrant & 1) ? sin_r : cos_r;
    *s_out = (quadrant & 2) ? -s : s;
    *c_out = ((quadrant + 1) & 2) ? -c : c;
}

/* sincos_simd over n values (for the tests that hold it to libm) */
void vbi_sincos(long n, const double *x, double *s, double *c) {
    for (long i = 0; i < n; i++) sincos_simd(x[i], s + i, c + i);
}

/* x where keep is 1, +0 where it is 0, whatever x is, by masking its bits: gcc 12 leaves a loop scalar around
 * `keep ? x : 0.0` ("control flow in loop"), and x * keep would let a non-finite x through */
static inline double zero_unless(double x, uint64_t keep) {
    uint64_t bits;
    memcpy(&bits, &x, sizeof bits);
    bits &= -keep;
    memcpy(&x, &bits, sizeof x);
    return x;
}

/* The rail's forces on the two wheels of n lanes at once, as record.Recorder._wheels has them: P (vertical,
 * from λ = D u − r) and Q (lateral, from the creep law split between the wheels; NaN without contact, 0 for
 * a wheelset without lateral contact).  A lane is a lockstep batch's sample of one wheelset, or one wheelset
 * of a single run's train: the one formula for both, the lanes innermost (so that the table look-ups,
 * divisions and sin/cos vectorise).  lam: (3, n) λ; ci_p: (5, n) the contact inputs; f11, f12, w (static
 * load), mask: (n) each lane's wheelset constants; into pq (4, n): P left, P right, Q left, Q right.
 * v: the speed, floored as the creep law floors it.  The contact table and gauge are c0's (a batch's samples
 * share train, bridge and contact table). */
static void wheel_forces_lanes(const vbi_ctx *c0, long n, const double *restrict lam, const double *restrict ci_p,
                               const double *f11, const double *f12, const double *w, const double *mask, double v,
                               int has_contact, double *restrict pq) {
    int gn = (int)c0->geo_n;
    double *pl = pq, *pr = pq + n, *ql = pq + 2 * n, *qr = pq + 3 * n;
    double r0 = has_contact ? c0->r0 : 0.0, half_gauge = c0->half_gauge, q_off = has_contact ? 0.0 : NAN;
    int any_masked = 0;
    _Pragma("omp simd reduction(|:any_masked)")
    for (long t = 0; t < n; t++) {
        int masked = has_contact && mask[t] != 0.0;
        any_masked |= masked;
        double vertical = lam[t], lateral = lam[2 * n + t];
        double rfv = lam[n + t] - r0 * (masked ? lateral : 0.0);
        pl[t] = 0.5 * (vertical + rfv / half_gauge); pr[t] = 0.5 * (vertical - rfv / half_gauge);
        ql[t] = qr[t] = q_off;
    }
    if (!any_masked) return;
    const double *geo_b = c0->geo_base, *geo_d = c0->geo_diff, *rem_b = c0->rem_base, *rem_d = c0->rem_diff;
    double geo_inv_dy = c0->geo_inv_dy, geo_offset = c0->geo_offset, geo_tmax = c0->geo_tmax;
    double rem_y0 = c0->rem_y0, rem_inv_dy = c0->rem_inv_dy, rem_tmax = (double)(c0->rem_n - 1), h1 = c0->h1, g1 = c0->g1;
    _Pragma("omp simd")
    for (long t = 0; t < n; t++) {
        double y = ci_p[t], yaw = ci_p[n + t], y_dot = ci_p[2 * n + t], yaw_dot = ci_p[3 * n + t];
        double roll_track = ci_p[4 * n + t], lateral = lam[2 * n + t];
        double f11_t = f11[t], f12_t = f12[t], w_t = w[t], w_half = 0.5 * w_t;
        double tg = y * geo_inv_dy + geo_offset;
        tg = tg < 0.0 ? 0.0 : tg;
        tg = tg > geo_tmax ? geo_tmax : tg;
        int i = (int)tg; double fr = tg - (double)i; /* int indices: as in sincos_simd */
        double rl = geo_d[i] * fr + geo_b[i];
        double rr = geo_d[gn + i] * fr + geo_b[gn + i];
        double dl = geo_d[2 * gn + i] * fr + geo_b[2 * gn + i];
        double dr = geo_d[3 * gn + i] * fr + geo_b[3 * gn + i];
        double yaw_rate_v = yaw_dot / v, xi_y = y_dot / v - yaw;
        double sl, cl, sr, cr;
        sincos_simd(dl, &sl, &cl); sincos_simd(dr, &sr, &cr);
        double xl = yaw_rate_v - sl / rl, xr = yaw_rate_v + sr / rr;
        double grav = w_half * roll_track;
        double q_l = (-f11_t * xi_y - f12_t * xl) - w_half * (sl / cl) - grav;
        double q_r = (-f11_t * xi_y - f12_t * xr) + w_half * (sr / cr) - grav;
        double tt = (y - rem_y0) * rem_inv_dy;
        tt = tt < 0.0 ? 0.0 : tt;
        tt = tt > rem_tmax ? rem_tmax : tt;
        int j = (int)tt; double fj = tt - (double)j;
        double A = rem_b[j * 4] + fj * rem_d[j * 4];
        double B = rem_b[j * 4 + 1] + fj * rem_d[j * 4 + 1];
        double h = A + h1 * y, g = B + g1 * y;
        double total = -2.0 * f11_t * xi_y - f12_t * (2.0 * yaw_rate_v - h) - w_t * g - w_t * roll_track;
        double shift = 0.5 * (total - q_l - q_r);
        double corr = 0.5 * (lateral - total);
        /* a lane without lateral contact keeps its 0 (a padding lane's inputs may be anything) */
        uint64_t keep = mask[t] != 0.0;
        ql[t] = zero_unless((q_l + shift) + corr, keep);
        qr[t] = zero_unless((q_r + shift) + corr, keep);
    }
}

/* Wheelset `slot`'s constants in P lanes; the contact's numbers only with a contact (a context without one,
 * the standalone FMU's, has none) */
static void wheelset_lanes(const vbi_ctx *c0, long slot, long P, int has_contact, double *f11, double *f12, double *w,
                           double *mask) {
    double f11_s = 0.0, f12_s = 0.0, w_s = 0.0, mask_s = 0.0;
    if (has_contact) { f11_s = c0->f11[slot]; f12_s = c0->f12[slot]; w_s = c0->static_load[slot]; mask_s = c0->mask[slot]; }
    for (long t = 0; t < P; t++) {
        f11[t] = f11_s; f12[t] = f12_s; w[t] = w_s; mask[t] = mask_s;
    }
}

/* The wheels' P (p) and Q (q), left then right, of wheelset k of car `car` from one run's own u, r and ci
 * (λ = D u − r), as wheel_forces_lanes with one lane: the standalone FMU's entry; the time loop takes the
 * whole train at once (train_wheel_forces), a lockstep batch its samples (batch_peaks) */
#if defined(__GNUC__)
__attribute__((unused))
#endif
static void wheel_forces(const vbi_ctx *c, long car, long k, double v, int has_contact, double p[2], double q[2]) {
    long ni = c->ni, slot = car * c->nw + k;
    const double *d = c->d_ii + car * c->d_stride, *u = c->u + car * ni, *r = c->r + car * ni;
    double lam[3], f11, f12, w, mask, pq[4];
    for (long a = 0; a < 3; a++) {
        const double *da = d + (3 * k + a) * ni;
        double la = 0.0;
        for (long b = 0; b < ni; b++) la += da[b] * u[b];
        lam[a] = la - r[3 * k + a];
    }
    wheelset_lanes(c, slot, 1, has_contact, &f11, &f12, &w, &mask);
    wheel_forces_lanes(c, 1, lam, c->ci + slot * 5, &f11, &f12, &w, &mask, v, has_contact, pq);
    p[0] = pq[0]; p[1] = pq[1]; q[0] = pq[2]; q[1] = pq[3];
}

/* The wheel forces of every wheelset of one run's train at once, the lanes its (c w) slots: one vectorised
 * pass where one call per wheelset (P = 1) spent its time on the calls' fixed costs and scalar sin/cos.
 * Into pq (4, c w) as wheel_forces_lanes; the padding slots' numbers are not meant to be read. */
static void train_wheel_forces(const vbi_ctx *c, double v, int has_contact, double *restrict pq) {
    long nc = c->nc, nw = c->nw, ni = c->ni, n = nc * nw;
    double lam[3 * n], ci_p[5 * n], du[nc * ni];
    /* D u of every car in blocks (the cars side by side against the one D of identical cars) */
    if (c->d_stride == 0) cars_times(c, c->u, ni, ni, c->d_ii, ni, ni, du, ni, 0);
    else
        for (long car = 0; car < nc; car++)
            dots(c->u + car * ni, ni, 1, c->d_ii + car * c->d_stride, ni, ni, ni, du + car * ni, 0, 1, 0);
    for (long slot = 0; slot < n; slot++) {
        long row = (slot / nw) * ni + 3 * (slot % nw); /* the wheelset's first interface row */
        for (long a = 0; a < 3; a++) lam[a * n + slot] = du[row + a] - c->r[row + a];
        for (long m = 0; m < 5; m++) ci_p[m * n + slot] = c->ci[slot * 5 + m];
    }
    if (has_contact) wheel_forces_lanes(c, n, lam, ci_p, c->f11, c->f12, c->static_load, c->mask, v, 1, pq);
    else { /* the contact's numbers only with a contact (a context without one, the standalone FMU's, has none) */
        double zero[n];
        for (long t = 0; t < n; t++) zero[t] = 0.0;
        wheel_forces_lanes(c, n, lam, ci_p, zero, zero, zero, zero, v, 0, pq);
    }
}

/* The peaks (c->peaks, in vbi_core.step_state PEAKS' order) of station s: vertical displacement v and
 * acceleration av, lateral displacement l and acceleration al */
static void fold_station(vbi_ctx *c, long s, double v, double av, double l, double al) {
    long ns = c->n_stations;
    double *st_min = c->peaks, *st_max = st_min + ns, *st_lat = st_max + ns, *st_av = st_lat + ns, *st_al = st_av + ns;
    if (v < st_min[s]) st_min[s] = v;
    if (v > st_max[s]) st_max[s] = v;
    if (fabs(l) > st_lat[s]) st_lat[s] = fabs(l);
    if (fabs(av) > st_av[s]) st_av[s] = fabs(av);
    if (fabs(al) > st_al[s]) st_al[s] = fabs(al);
}

/* ... of car `car`'s body accelerations (vertical, lateral; either ignored where the car has no such slot) */
static void fold_carbody(vbi_ctx *c, long car, double acc_z, double acc_y) {
    long ns = c->n_stations, nc = c->nc;
    double *cb_v = c->peaks + 5 * ns, *cb_l = cb_v + nc;
    long sy = c->carbody_slot[2 * car], sz = c->carbody_slot[2 * car + 1];
    if (sz >= 0 && fabs(acc_z) > cb_v[car]) cb_v[car] = fabs(acc_z);
    if (sy >= 0 && fabs(acc_y) > cb_l[car]) cb_l[car] = fabs(acc_y);
}

/* The wheel forces' extremes of one wheelset in n lanes (pq: wheel_forces_lanes' P then Q, left then right, ld
 * apart) into the lanes' running extremes m (|Q| with a contact, |ΣQ|, Q/P, unloading; n each): comparisons that
 * skip NaN as numpy's fmax/nanmax do, fmax's rule written out so that the loop vectorises.  A batch's lanes are its
 * samples, a single run's one lane per wheelset call. */
static void fold_wheelset_lanes(long n, long ld, const double *restrict pq, const double *p0, int has_contact,
                                double *restrict m) {
    double p0l = p0[0], p0r = p0[1];
    double *m_aq = m, *m_hs = m + n, *m_qp = m + 2 * n, *m_un = m + 3 * n;
    _Pragma("omp simd")
    for (long t = 0; t < n; t++) {
        double pl = pq[t], pr = pq[ld + t], ql = pq[2 * ld + t], qr = pq[3 * ld + t];
        if (has_contact) {
            double al = fabs(ql), ar = fabs(qr);
            double aq = al != al ? ar : (ar != ar ? al : (al > ar ? al : ar));
            m_aq[t] = aq > m_aq[t] ? aq : m_aq[t];
            double hs = fabs(ql + qr);
            m_hs[t] = hs > m_hs[t] ? hs : m_hs[t];
        }
        double qpl = pl > 0.0 ? fabs(ql) / pl : (pl != pl ? NAN : INFINITY);
        double qpr = pr > 0.0 ? fabs(qr) / pr : (pr != pr ? NAN : INFINITY);
        m_qp[t] = qpl > m_qp[t] ? qpl : m_qp[t];
        m_qp[t] = qpr > m_qp[t] ? qpr : m_qp[t];
        double unl = (p0l - pl) / p0l, unr = (p0r - pr) / p0r;
        m_un[t] = unl > m_un[t] ? unl : m_un[t];
        m_un[t] = unr > m_un[t] ? unr : m_un[t];
    }
}

/* A car's extremes over its wheelsets (m: fold_wheelset_lanes' four, lane `lane` of n) into c's peaks: a NaN is
 * skipped, so the order of the folds does not change a peak */
static void fold_car_wheels(vbi_ctx *c, long car, const double *m, long n, long lane) {
    long ns = c->n_stations, nc = c->nc;
    double *q_max = c->peaks + 5 * ns + 2 * nc, *h_max = q_max + nc, *qp_max = h_max + nc, *un_max = qp_max + nc;
    if (m[lane] > q_max[car]) q_max[car] = m[lane];
    if (m[n + lane] > h_max[car]) h_max[car] = m[n + lane];
    if (m[2 * n + lane] > qp_max[car]) qp_max[car] = m[2 * n + lane];
    if (m[3 * n + lane] > un_max[car]) un_max[car] = m[3 * n + lane];
}

/* The responses behind summary.json at the current step, folded into c->peaks
 * (the same formulas as record.Recorder._base, _wheels and sinks.PeakTracker: wheel
 * loads from λ = D u − r, lateral wheel forces from the creep law split between
 * the wheels, then extremes that skip NaN as numpy's fmax/nanmax do). */
static void peaks_update(vbi_ctx *c, double speed, int has_contact, double speed_floor) {
    long nb = c->nb, nc = c->nc, nw = c->nw, nf = c->nf, ns = c->n_stations;
    long ntot = nc * nf + nb;
    const double *qb = c->state + nc * nf, *ab = c->state + 2 * ntot + nc * nf;
    /* the stations' displacements and accelerations: rows (q, a) against the stations' mode shapes */
    double sv[2 * ns + 1], sl[2 * ns + 1];
    dots(qb, ab - qb, 2, c->station_vertical, nb, ns, nb, sv, ns, 1, 0);
    dots(qb, ab - qb, 2, c->station_lateral, nb, ns, nb, sl, ns, 1, 0);
    for (long s = 0; s < ns; s++) fold_station(c, s, sv[s], sv[ns + s], sl[s], sl[ns + s]);
    double v = speed > speed_floor ? speed : speed_floor;
    long nslot = nc * nw;
    double pq[4 * nslot];
    train_wheel_forces(c, v, has_contact, pq);
    for (long car = 0; car < nc; car++) {
        const double *acc = c->state + 2 * ntot + car * nf;
        long sy = c->carbody_slot[2 * car], sz = c->carbody_slot[2 * car + 1];
        fold_carbody(c, car, sz >= 0 ? acc[sz] : 0.0, sy >= 0 ? acc[sy] : 0.0);
        double m[4] = {-INFINITY, -INFINITY, -INFINITY, -INFINITY};
        for (long k = 0; k < nw; k++) {
            long slot = car * nw + k;
            if (c->ws_valid[slot] != 0.0) fold_wheelset_lanes(1, nslot, pq + slot, c->wheel_p0 + slot * 2, has_contact, m);
        }
        fold_car_wheels(c, car, m, 1, 0);
    }
}

/* Fold the current step into the peaks (the run's first instant, before any step). */
void vbi_peaks(vbi_ctx *c, double speed, int has_contact, double speed_floor) {
    peaks_update(c, speed, has_contact, speed_floor);
}

/* The time loop: up to n steps of dt to the speeds speeds[k] (each reached at the
 * end of its step), with one condensed system (speed_ref).  ext_track: (n, c i, 3)
 * external track state per step, or NULL for the tables.  Step k (0-based) is
 * captured into recorder row row0 + m when (phase + k + 1) % every == 0; the loop
 * stops after the step that fills row row_cap - 1.  Every step is folded into the
 * peaks.  scal (in/out): time_s, position_m, speed_m_s, since_refresh, s_inv_valid;
 * counts (out): steps done, rows written.  Returns 0 or the code of the failing
 * step (vbi_step's), with scal and the state as they were before it. */
int vbi_advance(vbi_ctx *c, long n, double dt, const double *speeds, const double *ext_track, long refresh_steps,
                double speed_ref, int has_contact, double divergence_limit, double speed_floor, long every,
                long phase, long row0, long row_cap, double *scal, long *counts) {
    long nrow = c->nc * c->ni;
    double time = scal[0], position = scal[1], speed = scal[2];
    long since = (long)scal[3]; int s_inv_valid = scal[4] != 0.0;
    long row = row0, k = 0;
    int code = 0;
    const mode_runs mr = runs_of(c); /* once a call: the modes' support does not change */
    for (; k < n; k++) {
        double v = speeds[k];
        double accel = (v - speed) / dt;
        double pos = position + 0.5 * dt * (speed + v);
        if (ext_track) memcpy(c->track, ext_track + k * nrow * 3, sizeof(double) * nrow * 3);
        int refresh = !s_inv_valid || since >= refresh_steps;
        code = step_with(c, &mr, pos, v, accel, ext_track != 0, refresh, speed_ref, has_contact, divergence_limit,
                         speed_floor);
        if (refresh) { s_inv_valid = code != 2; since = 0; }
        since += 1;
        if (code) break;
        time += dt; position = pos; speed = v;
        peaks_update(c, v, has_contact, speed_floor);
        if ((phase + k + 1) % every == 0) {
            c->rec_time[row] = time; c->rec_position[row] = position; c->rec_speed[row] = speed;
            vbi_capture(c, row);
            row++;
            if (row >= row_cap) { k++; break; }
        }
    }
    scal[0] = time; scal[1] = position; scal[2] = speed; scal[3] = (double)since; scal[4] = s_inv_valid ? 1.0 : 0.0;
    counts[0] = k; counts[1] = row - row0;
    return code;
}

/* The time loop of a lockstep batch sample after sample, each with its single run's arithmetic:
 * vbi_advance_batch's fallback where the samples do not share their condensed matrices (or
 * the batch holds one sample).  cs[0] owns the mode shapes, their on-bridge flags and the
 * inverse of S, which every other context points at.  Arguments and result as
 * vbi_advance_batch. */
static long advance_batch_each(vbi_ctx **cs, long ns, long n, double dt, const double *speeds, long refresh_steps,
                       double speed_ref, int has_contact, double divergence_limit, double speed_floor, long every,
                       long phase, long row0, long row_cap, double *scal, long *counts, long *codes) {
    vbi_ctx *c0 = cs[0];
    mode_runs runs[ns]; /* once a call: the modes' support does not change */
    for (long s = 0; s < ns; s++) runs[s] = runs_of(cs[s]);
    double time = scal[0], position = scal[1], speed = scal[2];
    long since = (long)scal[3]; int s_inv_valid = scal[4] != 0.0;
    long row = row0, k = 0, failed = 0;
    for (; k < n; k++) {
        double v = speeds[k];
        double accel = (v - speed) / dt;
        double pos = position + 0.5 * dt * (speed + v);
        int refresh = !s_inv_valid || since >= refresh_steps;
        for (long s = 0; s < ns; s++) {
            vbi_ctx *c = cs[s];
            if (s > 0 && codes[s]) continue;
            kinematics(c, runs + s, pos, v, accel, 0, s == 0);
        }
        if (refresh) {
            s_inv_valid = vbi_refresh(c0) == 0;
            since = 0;
        }
        since += 1;
        if (!s_inv_valid) {
            for (long s = 0; s < ns; s++) if (!codes[s]) { codes[s] = 2; failed++; }
            break;
        }
        int capture = (phase + k + 1) % every == 0;
        for (long s = 0; s < ns; s++) {
            vbi_ctx *c = cs[s];
            if (codes[s]) continue;
            int code = solve_into(c, runs + s, v, speed_ref, has_contact, divergence_limit, speed_floor, c->state);
            if (code) { codes[s] = code; failed++; continue; }
            peaks_update(c, v, has_contact, speed_floor);
            if (capture) {
                c->rec_time[row] = time + dt; c->rec_position[row] = pos; c->rec_speed[row] = v;
                vbi_capture(c, row);
            }
        }
        time += dt; position = pos; speed = v;
        if (capture) {
            row++;
            if (row >= row_cap) { k++; break; }
        }
    }
    scal[0] = time; scal[1] = position; scal[2] = speed; scal[3] = (double)since; scal[4] = s_inv_valid ? 1.0 : 0.0;
    counts[0] = k; counts[1] = row - row0; counts[2] = 0;
    return failed;
}

/* ---- lockstep batches as multi-right-hand-side products ----------------------------
 * The samples of a batch share Φ, its on-bridge rows, S⁻¹ and the condensed
 * car matrices, so the products of a step are done for all live samples at once on
 * arrays laid out with the sample innermost (column s of a (rows, P) array is sample s;
 * P pads the live count to the panel width): each element of a shared matrix is loaded
 * once and multiplies a whole panel of samples, held in registers.  The contact (the
 * nonlinear remainder), the divergence check, the Newmark update and the peaks stay per
 * sample, in the sample's own buffers. */

/* Full-width panels (the v4 build): with P = 8 a row of a panel (a sample's 8 columns) is one v8d, one zmm
 * register.  A block of C of 8 rows × 1 vector (6 × 2, 4 × 3 where the width allows: fewer loads of A) stays
 * in registers while k runs: 8 to 12 independent sums cover the latency of the two fma ports (12 rows × 1 ran
 * out of general registers for the rows of A, no faster).  Each element of C is
 * summed over k in the same order as by mm_panels, so the numbers are the same.  Tail rows repeat the block's
 * last row instead of a narrower block: a repeated row is loaded, summed and stored twice with the same
 * numbers, where a short block would wait on fewer sums.  Without AVX-512 a v8d is no register (the v3 build
 * spends twice the time of mm_panels' own pw == 8 code, measured): those builds keep that code. */
#if defined(__AVX512F__)
typedef double v8d __attribute__((vector_size(64)));
static inline v8d v8_load(const double *p) { v8d v; memcpy(&v, p, sizeof v); return v; }
static inline void v8_store(double *p, v8d v) { memcpy(p, &v, sizeof v); }

/* MADD on a v8d, e a scalar */
#ifdef FP_FAST_FMA
#include <immintrin.h>
#define VMADD(e, b, c) ((v8d)_mm512_fmadd_pd(_mm512_set1_pd(e), (__m512d)(b), (__m512d)(c)))
#else
#define VMADD(e, b, c) ((e) * (b) + (c))
#endif

static inline void mm_block8(const long *r, long kn, const long *kl, const double *restrict A, long ars, long acs,
                             const double *restrict B, long ldb, double *restrict C, long ldc, long j0, const long nr,
                             const long nv) {
    v8d x[12][3];
    _Pragma("GCC unroll 12") for (long q = 0; q < nr; q++)
        _Pragma("GCC unroll 3") for (long v = 0; v < nv; v++) x[q][v] = v8_load(C + r[q] * ldc + j0 + 8 * v);
    for (long kk = 0; kk < kn; kk++) {
        long k = kl ? kl[kk] : kk;
        const double *b = B + k * ldb + j0;
        v8d bv[3];
        _Pragma("GCC unroll 3") for (long v = 0; v < nv; v++) bv[v] = v8_load(b + 8 * v);
        _Pragma("GCC unroll 12") for (long q = 0; q < nr; q++) {
            double e = A[r[q] * ars + k * acs];
            _Pragma("GCC unroll 3") for (long v = 0; v < nv; v++) x[q][v] = VMADD(e, bv[v], x[q][v]);
        }
    }
    _Pragma("GCC unroll 12") for (long q = 0; q < nr; q++)
        _Pragma("GCC unroll 3") for (long v = 0; v < nv; v++) v8_store(C + r[q] * ldc + j0 + 8 * v, x[q][v]);
}

/* as mm_block8 for rows of A contiguous in k (acs == 1, every k): a pointer per row, k four at a time, so that a
 * load of A takes no address arithmetic of its own (mm_block8's lea and imul per fma: 0.8x the time, measured) */
static inline void mm_block8d(const long *r, long kn, const double *restrict A, long ars, const double *restrict B,
                              long ldb, double *restrict C, long ldc, long j0, const long nr, const long nv) {
    v8d x[12][3];
    const double *a[12];
    _Pragma("GCC unroll 12") for (long q = 0; q < nr; q++) {
        a[q] = A + r[q] * ars;
        _Pragma("GCC unroll 3") for (long v = 0; v < nv; v++) x[q][v] = v8_load(C + r[q] * ldc + j0 + 8 * v);
    }
    const double *b = B + j0;
    long kk = 0;
    for (; kk + 4 <= kn; kk += 4) {
        _Pragma("GCC unroll 4") for (long u = 0; u < 4; u++) {
            v8d bv[3];
            _Pragma("GCC unroll 3") for (long v = 0; v < nv; v++) bv[v] = v8_load(b + u * ldb + 8 * v);
            _Pragma("GCC unroll 12") for (long q = 0; q < nr; q++)
                _Pragma("GCC unroll 3") for (long v = 0; v < nv; v++) x[q][v] = VMADD(a[q][u], bv[v], x[q][v]);
        }
        _Pragma("GCC unroll 12") for (long q = 0; q < nr; q++) a[q] += 4;
        b += 4 * ldb;
    }
    for (; kk < kn; kk++) {
        v8d bv[3];
        _Pragma("GCC unroll 3") for (long v = 0; v < nv; v++) bv[v] = v8_load(b + 8 * v);
        _Pragma("GCC unroll 12") for (long q = 0; q < nr; q++) {
            _Pragma("GCC unroll 3") for (long v = 0; v < nv; v++) x[q][v] = VMADD(a[q][0], bv[v], x[q][v]);
            a[q]++;
        }
        b += ldb;
    }
    _Pragma("GCC unroll 12") for (long q = 0; q < nr; q++)
        _Pragma("GCC unroll 3") for (long v = 0; v < nv; v++) v8_store(C + r[q] * ldc + j0 + 8 * v, x[q][v]);
}

#ifdef FP_FAST_FMA
#define MM_COLS8 1
/* the 8 × 8 transpose of x[0..8) (rows of 8 lanes) */
static inline void v8_transpose(__m512d *x) {
    __m512d t[8], u[8];
    for (int p = 0; p < 4; p++) {
        t[2 * p] = _mm512_unpacklo_pd(x[2 * p], x[2 * p + 1]);
        t[2 * p + 1] = _mm512_unpackhi_pd(x[2 * p], x[2 * p + 1]);
    }
    for (int h = 0; h < 2; h++) {
        u[4 * h] = _mm512_shuffle_f64x2(t[4 * h], t[4 * h + 2], 0x88);
        u[4 * h + 1] = _mm512_shuffle_f64x2(t[4 * h + 1], t[4 * h + 3], 0x88);
        u[4 * h + 2] = _mm512_shuffle_f64x2(t[4 * h], t[4 * h + 2], 0xdd);
        u[4 * h + 3] = _mm512_shuffle_f64x2(t[4 * h + 1], t[4 * h + 3], 0xdd);
    }
    for (int c = 0; c < 4; c++) {
        x[c] = _mm512_shuffle_f64x2(u[c], u[c + 4], 0x88);
        x[c + 4] = _mm512_shuffle_f64x2(u[c], u[c + 4], 0xdd);
    }
}

/* mm_block8 where A's columns are contiguous (ars == 1, rows i0.. without a row list: Φᵀ R): the block's rows
 * in the lanes, a sum per row vector and sample, so that one load of A serves 8 fmas (the loads of A were the
 * bound); a·b = b·a, so each element is the same fma chain.  C's rows are transposed in and out; rows from m on
 * are masked off. */
static inline void mm_cols8(long i0, long m, long kn, const long *kl, const double *restrict A, long acs,
                            const double *restrict B, long ldb, double *restrict C, long ldc, long j0, const long nv) {
    __m512d x[3][8];
    __mmask8 mk[3];
    _Pragma("GCC unroll 3") for (long v = 0; v < nv; v++) {
        long n = m - i0 - 8 * v;
        mk[v] = n >= 8 ? 0xff : (__mmask8)((1u << n) - 1);
        _Pragma("GCC unroll 8") for (long l = 0; l < 8; l++)
            x[v][l] = l < n ? _mm512_loadu_pd(C + (i0 + 8 * v + l) * ldc + j0) : _mm512_setzero_pd();
        v8_transpose(x[v]);
    }
    for (long kk = 0; kk < kn; kk++) {
        long k = kl ? kl[kk] : kk;
        const double *a = A + k * acs + i0, *b = B + k * ldb + j0;
        __m512d av[3];
        _Pragma("GCC unroll 3") for (long v = 0; v < nv; v++) av[v] = _mm512_maskz_loadu_pd(mk[v], a + 8 * v);
        _Pragma("GCC unroll 8") for (long l = 0; l < 8; l++) {
            __m512d e = _mm512_set1_pd(b[l]);
            _Pragma("GCC unroll 3") for (long v = 0; v < nv; v++) x[v][l] = _mm512_fmadd_pd(av[v], e, x[v][l]);
        }
    }
    _Pragma("GCC unroll 3") for (long v = 0; v < nv; v++) {
        long n = m - i0 - 8 * v;
        v8_transpose(x[v]);
        _Pragma("GCC unroll 8") for (long l = 0; l < 8; l++)
            if (l < n) _mm512_storeu_pd(C + (i0 + 8 * v + l) * ldc + j0, x[v][l]);
    }
}
#endif

/* as mm_panels for pw == 8: blocks of 8 rows × 1 vector, 6 × 2 or 4 × 3 (the widest strip the width leaves) */
static inline __attribute__((always_inline)) void mm_wide8(long m, const long *il, long kn, const long *kl,
                                                           const double *restrict A, long ars, long acs,
                                                           const double *restrict B, long ldb, double *restrict C,
                                                           long ldc, long width, const int dense) {
#ifdef MM_COLS8
    if (!dense && ars == 1 && !il) {
        for (long j0 = 0; j0 < width; j0 += 8)
            for (long i = 0; i < m; i += 24) {
                long nv = (m - i + 7) / 8;
                if (nv >= 3) mm_cols8(i, m, kn, kl, A, acs, B, ldb, C, ldc, j0, 3);
                else if (nv == 2) mm_cols8(i, m, kn, kl, A, acs, B, ldb, C, ldc, j0, 2);
                else mm_cols8(i, m, kn, kl, A, acs, B, ldb, C, ldc, j0, 1);
            }
        return;
    }
#endif
    for (long j0 = 0; j0 < width;) {
        long nv = width - j0 >= 24 ? 3 : width - j0 >= 16 ? 2 : 1, nr = nv == 1 ? 8 : 12 / nv;
        for (long i = 0; i < m; i += nr) {
            long r[12];
            for (long q = 0; q < nr; q++) { long iq = i + q < m ? i + q : m - 1; r[q] = il ? il[iq] : iq; }
            if (dense) {
                if (nv == 3) mm_block8d(r, kn, A, ars, B, ldb, C, ldc, j0, 4, 3);
                else if (nv == 2) mm_block8d(r, kn, A, ars, B, ldb, C, ldc, j0, 6, 2);
                else mm_block8d(r, kn, A, ars, B, ldb, C, ldc, j0, 8, 1);
            } else if (nv == 3) mm_block8(r, kn, kl, A, ars, acs, B, ldb, C, ldc, j0, 4, 3);
            else if (nv == 2) mm_block8(r, kn, kl, A, ars, acs, B, ldb, C, ldc, j0, 6, 2);
            else mm_block8(r, kn, kl, A, ars, acs, B, ldb, C, ldc, j0, 8, 1);
        }
        j0 += 8 * nv;
    }
}
#endif

/* C[i][0..width) += Σ_k A(i, k) B[k][0..width) for rows i (il[i] if il) and k (kl[k] if kl);
 * A(i, k) = A[i * ars + k * acs]; width a multiple of the panel pw (4 or 8, a constant where inlined):
 * a block of 4 rows × pw columns of C is held in registers while k runs. */
static inline void mm_panels(long m, const long *il, long kn, const long *kl, const double *restrict A, long ars,
                             long acs, const double *restrict B, long ldb, double *restrict C, long ldc, long width,
                             const long pw, const int dense) {
    if (dense) { kl = 0; acs = 1; } /* constants where inlined: plain rows of A, every k */
#if defined(__AVX512F__)
    if (pw == 8) { mm_wide8(m, il, kn, kl, A, ars, acs, B, ldb, C, ldc, width, dense); return; }
#endif
    for (long j0 = 0; j0 < width; j0 += pw) {
        long i = 0;
        /* narrow panels: 8 rows at a time, so that enough sums are in flight */
        if (pw == 4) for (; i + 8 <= m; i += 8) {
            long r[8];
            for (long q = 0; q < 8; q++) r[q] = il ? il[i + q] : i + q;
            double x[8][4];
            for (long q = 0; q < 8; q++) for (long t = 0; t < 4; t++) x[q][t] = C[r[q] * ldc + j0 + t];
            for (long kk = 0; kk < kn; kk++) {
                long k = kl ? kl[kk] : kk;
                const double *b = B + k * ldb + j0;
                double b0 = b[0], b1 = b[1], b2 = b[2], b3 = b[3];
                for (long q = 0; q < 8; q++) {
                    double e = A[r[q] * ars + k * acs];
                    x[q][0] = MADD(e, b0, x[q][0]); x[q][1] = MADD(e, b1, x[q][1]);
                    x[q][2] = MADD(e, b2, x[q][2]); x[q][3] = MADD(e, b3, x[q][3]);
                }
            }
            for (long q = 0; q < 8; q++) for (long t = 0; t < 4; t++) C[r[q] * ldc + j0 + t] = x[q][t];
        }
        for (; i + 4 <= m; i += 4) {
            long r0 = il ? il[i] : i, r1 = il ? il[i + 1] : i + 1;
            long r2 = il ? il[i + 2] : i + 2, r3 = il ? il[i + 3] : i + 3;
            double *c0 = C + r0 * ldc + j0, *c1 = C + r1 * ldc + j0;
            double *c2 = C + r2 * ldc + j0, *c3 = C + r3 * ldc + j0;
            double x0[8], x1[8], x2[8], x3[8];
            for (long t = 0; t < pw; t++) { x0[t] = c0[t]; x1[t] = c1[t]; x2[t] = c2[t]; x3[t] = c3[t]; }
            const double *a0 = A + r0 * ars, *a1 = A + r1 * ars, *a2 = A + r2 * ars, *a3 = A + r3 * ars;
            for (long kk = 0; kk < kn; kk++) {
                long k = kl ? kl[kk] : kk;
                const double *b = B + k * ldb + j0;
                double e0 = a0[k * acs], e1 = a1[k * acs], e2 = a2[k * acs], e3 = a3[k * acs];
                _Pragma("omp simd")
                for (long t = 0; t < pw; t++) {
                    double bt = b[t];
                    x0[t] = MADD(e0, bt, x0[t]); x1[t] = MADD(e1, bt, x1[t]); x2[t] = MADD(e2, bt, x2[t]); x3[t] = MADD(e3, bt, x3[t]);
                }
            }
            for (long t = 0; t < pw; t++) { c0[t] = x0[t]; c1[t] = x1[t]; c2[t] = x2[t]; c3[t] = x3[t]; }
        }
        for (; i < m; i++) {
            long r0 = il ? il[i] : i;
            double *c0 = C + r0 * ldc + j0, x0[8];
            for (long t = 0; t < pw; t++) x0[t] = c0[t];
            const double *a0 = A + r0 * ars;
            for (long kk = 0; kk < kn; kk++) {
                long k = kl ? kl[kk] : kk;
                const double *b = B + k * ldb + j0;
                double e0 = a0[k * acs];
                _Pragma("omp simd")
                for (long t = 0; t < pw; t++) x0[t] = MADD(e0, b[t], x0[t]);
            }
            for (long t = 0; t < pw; t++) c0[t] = x0[t];
        }
    }
}

#define MM_VARIANT(name, pw, dense)                                                                          \
static void name(long m, const long *il, long kn, const long *kl, const double *A, long ars, long acs, const double *B, \
                 long ldb, double *C, long ldc, long width) {                                                      \
    mm_panels(m, il, kn, kl, A, ars, acs, B, ldb, C, ldc, width, pw, dense);                                       \
}
MM_VARIANT(mm8, 8, 0)
MM_VARIANT(mm4, 4, 0)
MM_VARIANT(mm8d, 8, 1)
MM_VARIANT(mm4d, 4, 1)

typedef struct {
    long P, pw;          /* padded sample count, panel width (4 or 8) */
    mode_runs mr;        /* each interface component's run of modes (runs_of) */
    long non; long *on;  /* on-bridge interface rows */
    /* where the modes' shapes do not reach every component (the decoupled in-plane and out-of-plane modes of a
     * symmetric deck): structured, the on-bridge rows by component (onc, from onc_start[k]; the modes that reach
     * component k are its run, mr), the modes by support pattern s = 1..7 (gmodes, from gstart[s]) and the
     * on-bridge rows of the components of pattern s (grows + s (c i), grow_n[s]) */
    int structured;
    long *onc, onc_start[4], *gmodes, gstart[9], *grows, grow_n[8];
    /* and the modes the rows of S⁻¹ of each pattern's modes read (ik, from ik_start[s]: S⁻¹ of a symmetric deck
     * under symmetric cars does not couple its in-plane and out-of-plane modes), set after each refresh */
    long *ik, ik_start[9];
    double *X;   /* (N, 3, P): the bridge's q, v, a of the last step */
    double *PS;  /* (c i, 3, P): Φ [q v a] */
    double *WV;  /* (c, P, nin): the cars' input vectors, a row per sample */
    double *O;   /* (c, f + i, P): W w + w_const */
    double *R, *T, *U; /* (c i, P) */
    double *HB, *QB, *DQ, *SQ; /* (N, P); SQ: the right-hand sides of the products with S⁻¹ */
    double *QF;  /* (c f, P) */
    double *DZ;  /* (c, 4 w, P): the change of each sample's remainder */
    double *A6;  /* (2, c i, N): Φ', Φ'' at the interface rows */
    double *C6;  /* (c i, 2 P) and (c i, P): Φ' [q v], Φ'' q */
    double *SP;  /* (c f + N, 3, P): the samples' states (q, v, a) from step to step; X is its bridge rows */
    long ntot;   /* its rows, c f + N */
    double *WT;  /* (c, nin, P): the cars' input vectors with the sample innermost, for the factored car products */
    double *Y;   /* (f + i, P): one car's B WT */
} batch_work;

typedef void (*mm_fn)(long, const long *, long, const long *, const double *, long, long, const double *, long,
                      double *, long, long);

/* whether the list l[0..n) is one run l[0], l[0] + 1, .. */
static inline int is_run(const long *l, long n) {
    if (!l || n <= 0) return 0;
    for (long t = 1; t < n; t++) if (l[t] != l[0] + t) return 0;
    return 1;
}

/* through a table: the panel kernels are compiled once each, for any arguments (not specialised per call site).
 * A list of rows or of k that is one run (the stepper holds each support pattern's modes side by side:
 * vbi_core.stepper.mode_order) is taken as offsets, so that the product runs on the dense kernels (the same
 * chains of multiply-adds; the indirect ones take 1.25x the time per multiply-add) */
static void bmm(const batch_work *bw, long m, const long *il, long kn, const long *kl, const double *A, long ars,
                long acs, const double *B, long ldb, double *C, long ldc, long width) {
    static mm_fn const table[4] = {mm4, mm8, mm4d, mm8d};
    if (is_run(kl, kn)) { A += kl[0] * acs; B += kl[0] * ldb; kl = 0; }
    if (is_run(il, m)) { A += il[0] * ars; C += il[0] * ldc; il = 0; }
    table[(bw->pw == 8) + 2 * (kl == 0 && acs == 1)](m, il, kn, kl, A, ars, acs, B, ldb, C, ldc, width);
}

/* C += A B over the on-bridge rows of A (Φ, Φ' or Φ'' at the interface rows, (c i, N)): each component's rows over
 * its run of modes (runs_of), the other entries being exactly zero, so that each sum is the full sum's chain of
 * multiply-adds without its zero terms — the same number to the bit */
static void bmm_rows(const vbi_ctx *c, const batch_work *bw, const double *A, const double *B, long ldb, double *C,
                     long ldc, long width) {
    long nb = c->nb;
    if (!bw->structured) { bmm(bw, bw->non, bw->on, nb, 0, A, nb, 1, B, ldb, C, ldc, width); return; }
    for (int k = 0; k < 3; k++) {
        long r0 = bw->onc_start[k], nr = bw->onc_start[k + 1] - r0, lo = bw->mr.lo[k], n = bw->mr.hi[k] - lo;
        if (nr && n > 0) bmm(bw, nr, bw->onc + r0, n, 0, A + lo, nb, 1, B + lo * ldb, ldb, C, ldc, width);
    }
}

/* C += Aᵀ B for the modes (C's rows) over the on-bridge interface rows (B's rows): the modes of each support
 * pattern over the rows of the components they reach, in the rows' order (again each chain without its zeros) */
static void bmm_modes(const vbi_ctx *c, const batch_work *bw, const double *A, const double *B, long ldb, double *C,
                      long ldc, long width) {
    long nb = c->nb, nrow = c->nc * c->ni;
    if (!bw->structured) { bmm(bw, nb, 0, bw->non, bw->on, A, 1, nb, B, ldb, C, ldc, width); return; }
    for (int s = 1; s < 8; s++) {
        long m0 = bw->gstart[s], m = bw->gstart[s + 1] - m0, nr = bw->grow_n[s];
        if (m && nr) bmm(bw, m, bw->gmodes + m0, nr, bw->grows + s * nrow, A, 1, nb, B, ldb, C, ldc, width);
    }
}

/* The on-bridge rows of bw->on by component and by the components of each support pattern present */
static void split_rows(batch_work *bw, long nrow) {
    if (!bw->structured) return;
    long q = 0;
    for (int k = 0; k < 3; k++) {
        bw->onc_start[k] = q;
        for (long t = 0; t < bw->non; t++) if (bw->on[t] % 3 == k) bw->onc[q++] = bw->on[t];
    }
    bw->onc_start[3] = q;
    for (int s = 1; s < 8; s++) {
        long n = 0;
        if (bw->gstart[s + 1] > bw->gstart[s])
            for (long t = 0; t < bw->non; t++) if ((s >> (bw->on[t] % 3)) & 1) bw->grows[s * nrow + n++] = bw->on[t];
        bw->grow_n[s] = n;
    }
}

/* the components mode n reaches (bits z, roll, y) */
static inline long mode_pattern(const vbi_ctx *c, long n) { return c->mode_support ? c->mode_support[n] & 7 : 7; }

/* The support lists of the batch (bw->gmodes, gstart, structured) from c's mode_support */
static void support_lists(const vbi_ctx *c, batch_work *bw) {
    long nb = c->nb;
    bw->structured = 0;
    for (int s = 0; s < 9; s++) bw->gstart[s] = 0;
    for (long n = 0; n < nb; n++) {
        long m = mode_pattern(c, n);
        bw->structured |= m != 7;
        bw->gstart[m + 1]++;
    }
    for (int s = 1; s < 9; s++) bw->gstart[s] += bw->gstart[s - 1];
    long fill[8];
    for (int s = 0; s < 8; s++) fill[s] = bw->gstart[s];
    for (long n = 0; n < nb; n++) bw->gmodes[fill[mode_pattern(c, n)]++] = n;
}

static int same_support(const vbi_ctx *c0, const vbi_ctx *c) {
    for (long n = 0; n < c0->nb; n++) if (mode_pattern(c0, n) != mode_pattern(c, n)) return 0;
    return 1;
}

/* Y = S⁻¹ B for the P columns of B (n, P) (Y and B distinct): a product with the inverse in s_inv, each pattern's
 * rows over the columns they hold nonzero (every one, unstructured: one dense product) */
static void binv(const batch_work *bw, const double *inv, long n, const double *B, double *Y) {
    memset(Y, 0, sizeof(double) * n * bw->P);
    if (!bw->structured) { bmm(bw, n, 0, n, 0, inv, n, 1, B, bw->P, Y, bw->P, bw->P); return; }
    for (int s = 0; s < 8; s++) {
        long m0 = bw->gstart[s], m = bw->gstart[s + 1] - m0, k0 = bw->ik_start[s], kn = bw->ik_start[s + 1] - k0;
        if (m && kn) bmm(bw, m, bw->gmodes + m0, kn, kn == n ? 0 : bw->ik + k0, inv, n, 1, B, bw->P, Y, bw->P, bw->P);
    }
}

/* bw->ik: for each support pattern's modes, the columns of S⁻¹ their rows hold nonzero (a NaN counts) */
static void inverse_lists(const vbi_ctx *c, batch_work *bw) {
    if (!bw->structured) return;
    long nb = c->nb, q = 0;
    for (int s = 0; s < 8; s++) {
        bw->ik_start[s] = q;
        long m0 = bw->gstart[s], m1 = bw->gstart[s + 1];
        if (m1 > m0)
            for (long k = 0; k < nb; k++) {
                int any = 0;
                for (long t = m0; t < m1 && !any; t++) any = c->s_inv[bw->gmodes[t] * nb + k] != 0.0;
                if (any) bw->ik[q++] = k;
            }
    }
    bw->ik_start[8] = q;
}

/* O (+)= W · WV car by car, all samples at once: B (c, P, kn) holds each sample's input vector of a car as a row
 * (the columns col0.. of W taken: all of them, or the z columns), so that a block of samples meets a block of
 * W's rows in one pass (dots); with identical cars the one W stays in cache */
static void car_products(const vbi_ctx *c, const batch_work *bw, long col0, long kn, const double *B, int accumulate) {
    long rows = c->nf + c->ni, P = bw->P, nc = c->nc;
    for (long car = 0; car < nc; car++)
        dots(B + car * P * kn, kn, P, c->w_matrix + car * c->w_stride + col0, c->nin, rows, kn, bw->O + car * rows * P,
             1, P, accumulate);
}

/* Y[a][0..pw) = Σ over B's entries (a, k) of B_ak X[k][0..pw), the rows of one car, a panel of pw samples:
 * two sums in flight per row (the entries alternate between them), held in registers */
static inline void sparse_rows(const long *ptr, long nrows, const long *col, const double *val, const double *restrict X,
                               long ldx, double *restrict Y, long ldy, const long pw) {
    for (long a = 0; a < nrows; a++) {
        double s0[16] = {0.0}, s1[16] = {0.0};
        long e = ptr[a], end = ptr[a + 1];
        for (; e + 2 <= end; e += 2) {
            const double *x0 = X + col[e] * ldx, *x1 = X + col[e + 1] * ldx;
            double v0 = val[e], v1 = val[e + 1];
            for (long t = 0; t < pw; t++) { s0[t] = MADD(v0, x0[t], s0[t]); s1[t] = MADD(v1, x1[t], s1[t]); }
        }
        if (e < end) {
            const double *x0 = X + col[e] * ldx; double v0 = val[e];
            for (long t = 0; t < pw; t++) s0[t] = MADD(v0, x0[t], s0[t]);
        }
        for (long t = 0; t < pw; t++) Y[a * ldy + t] = s0[t] + s1[t];
    }
}

/* O = W · WV + w_const car by car (factored_panel, the samples as lanes; WT: (c, nin, P)) */
static void factored_car_products(const vbi_ctx *c, const batch_work *bw) {
    long rows = c->nf + c->ni, nin = c->nin, P = bw->P;
    for (long car = 0; car < c->nc; car++)
        factored_panel(c, c->cp_ptr + car * c->cp_stride, c->t_solve + car * c->t_stride, bw->WT + car * nin * P,
                       c->w_const + car * c->wc_stride, 0, P, bw->Y, bw->O + car * rows * P, P, P, bw->pw);
}

/* R = the interface rows of O */
static void batch_r(const vbi_ctx *c, batch_work *bw) {
    long nc = c->nc, ni = c->ni, nf = c->nf, P = bw->P;
    for (long car = 0; car < nc; car++)
        for (long a = 0; a < ni; a++)
            memcpy(bw->R + (car * ni + a) * P, bw->O + (car * (nf + ni) + nf + a) * P, sizeof(double) * P);
}

/* U = Φ QB (zero off the bridge) */
static void batch_phi_times(const vbi_ctx *c, batch_work *bw) {
    long P = bw->P;
    memset(bw->U, 0, sizeof(double) * c->nc * c->ni * P);
    bmm_rows(c, bw, c->phi, bw->QB, P, bw->U, P, P);
}

/* as refine: QB += S0⁻¹ (HB − Λ QB + Φᵀ (R − D U)) */
static void batch_refine(const vbi_ctx *c, batch_work *bw) {
    long nc = c->nc, ni = c->ni, nb = c->nb, P = bw->P;
    /* T = R − D U, car by car */
    memset(bw->T, 0, sizeof(double) * nc * ni * P);
    for (long car = 0; car < nc; car++)
        bmm(bw, ni, 0, ni, 0, c->d_ii + car * c->d_stride, ni, 1, bw->U + car * ni * P, P, bw->T + car * ni * P, P, P);
    for (long j = 0; j < nc * ni * P; j++) bw->T[j] = bw->R[j] - bw->T[j];
    memset(bw->SQ, 0, sizeof(double) * nb * P);
    bmm_modes(c, bw, c->phi, bw->T, P, bw->SQ, P, P);
    for (long n = 0; n < nb; n++) {
        double lam = c->bridge_diag[n];
        for (long t = 0; t < P; t++) bw->SQ[n * P + t] = bw->SQ[n * P + t] + bw->HB[n * P + t] - lam * bw->QB[n * P + t];
    }
    binv(bw, c->s_inv, nb, bw->SQ, bw->DQ);
    for (long j = 0; j < nb * P; j++) bw->QB[j] += bw->DQ[j];
}

/* as recover: U = Φ QB; QF = O_q − G U */
static void batch_recover(const vbi_ctx *c, batch_work *bw) {
    long nc = c->nc, ni = c->ni, nf = c->nf, P = bw->P;
    batch_phi_times(c, bw);
    memset(bw->QF, 0, sizeof(double) * nc * nf * P);
    for (long car = 0; car < nc; car++) {
        bmm(bw, nf, 0, ni, 0, c->g_fi + car * c->g_stride, ni, 1, bw->U + car * ni * P, P, bw->QF + car * nf * P,
            P, P);
        for (long f = 0; f < nf; f++)
            for (long t = 0; t < P; t++)
                bw->QF[(car * nf + f) * P + t] = bw->O[(car * (nf + ni) + f) * P + t] - bw->QF[(car * nf + f) * P + t];
    }
}

/* The track state of one sample at the new position (its own table; no convective terms) */
static void track_state(vbi_ctx *c, double position, double speed, double accel) {
    long nrows = c->nc * c->nw;
    for (long k = 0; k < nrows; k++) {
        double x = position + c->offsets[k];
        track_at(c, k, x, speed, accel);
        prefetch_track_row(c, x, speed);
    }
}

/* track_state for the live samples of a batch from their tables side by side (lanes: (track_n + 2, ns, 9), one grid,
 * as vbi_advance_batch's track_lanes): the same wheel positions, so the same row, fraction and look-ahead row for
 * every sample, found once per wheelset, and a wheelset's rows of all samples one stretch of memory; each sample's
 * numbers as track_at's (track_row's formula).  Returns 0 (nothing done) without the table. */
static int batch_track_state(vbi_ctx **cs, const long *live, long L, double position, double speed, double accel,
                             const double *lanes, long ns) {
    if (!lanes) return 0;
    const vbi_ctx *c0 = cs[live[0]];
    long nrows = c0->nc * c0->nw, n = c0->track_n;
    double g[9 * ns];
    for (long k = 0; k < nrows; k++) {
        double x = position + c0->offsets[k];
        double t = x * c0->track_scale + c0->track_offset;
        double ta = (x + speed * VBI_LOOKAHEAD_S) * c0->track_scale + c0->track_offset;
        if (t < 0.0) t = 0.0;
        int inside = t < (double)(n + 1);
        long i = inside ? (long)t : n + 1;
        double f = inside ? t - (double)i : 0.0;
        const double *b = lanes + i * ns * 9, *e = b + ns * 9;
        if (inside) {
            _Pragma("omp simd")
            for (long m = 0; m < 9 * ns; m++) g[m] = (e[m] - b[m]) * f + b[m];
        } else memcpy(g, b, sizeof(double) * 9 * ns);
        for (long j = 0; j < L; j++) track_write(cs[live[j]], k, g + live[j] * 9, speed, accel);
        if (ta > 0.0 && ta < (double)(n + 1)) prefetch_bytes(lanes + (long)ta * ns * 9, sizeof(double) * 18 * ns);
    }
    return 1;
}

/* The mode shapes at the new position (shared): each component's run of modes (runs_of; the rest of a row stays
 * zero, as in the table) */
static void mode_shapes(vbi_ctx *c, const mode_runs *mr, double position, double speed) {
    long nrows = c->nc * c->nw, nb = c->nb;
    for (long k = 0; k < nrows; k++) {
        double x = position + c->offsets[k];
        double tk = x * c->mode_scale + c->mode_offset;
        long on = tk > 0.0 && tk < (double)(c->mode_n + 1);
        c->on_bridge[k] = on;
        if (on)
            for (int comp = 0; comp < 3; comp++) {
                long o = comp * nb + mr->lo[comp];
                gather_run(c->mode_base + o, 3 * nb, mr->hi[comp] - mr->lo[comp], tk, c->phi + k * 3 * nb + o);
            }
        else memset(c->phi + k * 3 * nb, 0, sizeof(double) * 3 * nb);
        prefetch_mode_rows(c, x, speed, tk);
    }
}

/* The live samples' states into the panel SP (their columns 0..L, the padding columns zero): the batch
 * keeps its states there from step to step, sample innermost, so that the Newmark update and the reads of
 * the bridge state are whole-panel operations; each sample's own state is written back (panel_store)
 * only where something else reads it (a capture, the end of the call, a change of the live set). */
static void panel_load(vbi_ctx **cs, const long *live, long L, batch_work *bw) {
    long P = bw->P, ntot = bw->ntot;
    memset(bw->SP, 0, sizeof(double) * ntot * 3 * P);
    for (long j = 0; j < L; j++) {
        const double *st = cs[live[j]]->state;
        for (long i = 0; i < ntot; i++)
            for (long k = 0; k < 3; k++) bw->SP[(i * 3 + k) * P + j] = st[k * ntot + i];
    }
}

/* Column j of the panels into sample c's own buffers: its state, u and r, as vbi_solve leaves them */
static void panel_store(vbi_ctx *c, const batch_work *bw, long j) {
    long P = bw->P, ntot = bw->ntot, nrow = c->nc * c->ni;
    for (long i = 0; i < ntot; i++)
        for (long k = 0; k < 3; k++) c->state[k * ntot + i] = bw->SP[(i * 3 + k) * P + j];
    for (long a = 0; a < nrow; a++) { c->u[a] = bw->U[a * P + j]; c->r[a] = bw->R[a * P + j]; }
}

/* Row k of the recorder blocks of the live samples straight from the panels: what vbi_capture copies
 * after panel_store (the state's q and a rows, u, r), and each sample's own ci */
static void batch_capture(vbi_ctx **cs, const long *live, long L, const batch_work *bw, long k) {
    const vbi_ctx *c0 = cs[live[0]];
    long P = bw->P, n = c0->rec_n, nrow = c0->nc * c0->ni, i = 0;
#ifdef MM_COLS8
    /* 8 recorded coordinates × 8 samples at a time, transposed in registers: a sample's row gets whole-vector
     * stores, where the scalar loop below writes 2 × L streams a double at a time (~4 % of a campaign batch) */
    if (P % 8 == 0)
        for (; i + 8 <= n; i += 8) {
            const double *row[8];
            _Pragma("GCC unroll 8") for (long l = 0; l < 8; l++) row[l] = bw->SP + c0->rec_index[i + l] * 3 * P;
            for (long j0 = 0; j0 < L; j0 += 8)
                for (long part = 0; part < 2; part++) { /* q, then a (two P further on) */
                    __m512d x[8];
                    _Pragma("GCC unroll 8") for (long l = 0; l < 8; l++) x[l] = _mm512_loadu_pd(row[l] + 2 * P * part + j0);
                    v8_transpose(x);
                    for (long t = 0; t < 8 && j0 + t < L; t++)
                        _mm512_storeu_pd(cs[live[j0 + t]]->rec_state + k * 2 * n + n * part + i, x[t]);
                }
        }
#endif
    for (; i < n; i++) {
        const double *q = bw->SP + c0->rec_index[i] * 3 * P, *a = q + 2 * P;
        for (long j = 0; j < L; j++) {
            double *dst = cs[live[j]]->rec_state + k * 2 * n + i;
            dst[0] = q[j];
            dst[n] = a[j];
        }
    }
    for (long j = 0; j < L; j++) {
        vbi_ctx *c = cs[live[j]];
        if (c->rec_u) for (long a = 0; a < nrow; a++) c->rec_u[k * nrow + a] = bw->U[a * P + j];
        if (c->rec_r) for (long a = 0; a < nrow; a++) c->rec_r[k * nrow + a] = bw->R[a * P + j];
        if (c->rec_ci) memcpy(c->rec_ci + k * c->nc * c->nw * 5, c->ci, sizeof(double) * c->nc * c->nw * 5);
    }
}

/* codes_step[j] = 1 where sample j diverged: as vbi_solve, the largest |q_f| (any NaN counts) and a
 * finite bridge, every sample at once */
static void batch_diverged(const batch_work *bw, long L, long nvf, long nb, double divergence_limit, int *codes_step) {
    long P = bw->P;
    double big[P], sumb[P]; int nan[P];
    for (long t = 0; t < P; t++) { big[t] = 0.0; sumb[t] = 0.0; nan[t] = 0; }
    for (long a = 0; a < nvf; a++) {
        const double *q = bw->QF + a * P;
        _Pragma("omp simd")
        for (long t = 0; t < P; t++) { double v = fabs(q[t]); nan[t] |= v != v; big[t] = v > big[t] ? v : big[t]; }
    }
    for (long n = 0; n < nb; n++) {
        const double *q = bw->QB + n * P;
        _Pragma("omp simd")
        for (long t = 0; t < P; t++) sumb[t] += q[t];
    }
    for (long j = 0; j < L; j++)
        if (!codes_step[j] && (nan[j] || !(big[j] < divergence_limit) || !isfinite(sumb[j]))) codes_step[j] = 1;
}

/* The Newmark update of the panel's rows first..end from the new displacements Q (rows of P, from `first`) */
static void panel_newmark(const vbi_ctx *c, batch_work *bw, long first, long end, const double *Q) {
    long P = bw->P;
    const double *U = c->nm_update, *g = c->nm_gain;
    const double u00 = U[0], u01 = U[1], u02 = U[2], u10 = U[3], u11 = U[4], u12 = U[5];
    const double u20 = U[6], u21 = U[7], u22 = U[8], g0 = g[0], g1 = g[1], g2 = g[2];
    for (long i = first; i < end; i++) {
        double *restrict s = bw->SP + i * 3 * P;
        const double *restrict q = Q + (i - first) * P;
        _Pragma("omp simd")
        for (long t = 0; t < P; t++) {
            double x0 = s[t], x1 = s[P + t], x2 = s[2 * P + t], y = q[t];
            s[t] = u00 * x0 + u01 * x1 + u02 * x2 + g0 * y;
            s[P + t] = u10 * x0 + u11 * x1 + u12 * x2 + g1 * y;
            s[2 * P + t] = u20 * x0 + u21 * x1 + u22 * x2 + g2 * y;
        }
    }
}



/* Whether sample c's peak inputs are those of c0 (the batch's peaks read c0's: the same bridge, train and
 * contact table make the same ones; checked, since only the Python side's binding guarantees it) */
static int same_peak_inputs(const vbi_ctx *c0, const vbi_ctx *c) {
    long ns = c0->n_stations, nb = c0->nb, ncw = c0->nc * c0->nw;
    if (c->n_stations != ns || c->half_gauge != c0->half_gauge || c->r0 != c0->r0 || c->h1 != c0->h1 || c->g1 != c0->g1
        || c->geo_n != c0->geo_n || c->geo_inv_dy != c0->geo_inv_dy || c->geo_offset != c0->geo_offset
        || c->geo_tmax != c0->geo_tmax || c->rem_n != c0->rem_n || c->rem_y0 != c0->rem_y0
        || c->rem_inv_dy != c0->rem_inv_dy)
        return 0;
    size_t dw = sizeof(double) * (size_t)ncw;
    if (memcmp(c->station_vertical, c0->station_vertical, sizeof(double) * (size_t)(ns * nb))
        || memcmp(c->station_lateral, c0->station_lateral, sizeof(double) * (size_t)(ns * nb))
        || memcmp(c->carbody_slot, c0->carbody_slot, sizeof(long) * (size_t)(2 * c0->nc))
        || memcmp(c->wheel_p0, c0->wheel_p0, 2 * dw) || memcmp(c->ws_valid, c0->ws_valid, dw)
        || memcmp(c->mask, c0->mask, dw) || memcmp(c->f11, c0->f11, dw) || memcmp(c->f12, c0->f12, dw)
        || memcmp(c->static_load, c0->static_load, dw))
        return 0;
    if (c->geo_base != c0->geo_base && c0->geo_n > 0
        && (memcmp(c->geo_base, c0->geo_base, sizeof(double) * (size_t)(5 * c0->geo_n))
            || memcmp(c->geo_diff, c0->geo_diff, sizeof(double) * (size_t)(5 * c0->geo_n))))
        return 0;
    if (c->rem_base != c0->rem_base && c0->rem_n > 0
        && (memcmp(c->rem_base, c0->rem_base, sizeof(double) * (size_t)(4 * c0->rem_n))
            || memcmp(c->rem_diff, c0->rem_diff, sizeof(double) * (size_t)(4 * c0->rem_n))))
        return 0;
    return 1;
}

/* peaks_update for the samples that have just stepped (codes_step 0), from the panels: the stations' and car
 * bodies' responses from the new state SP, the wheel forces from U, R and each sample's ci; every column at
 * once, then each sample's extremes */
static void batch_peaks(vbi_ctx **cs, const long *live, long L, const batch_work *bw, const int *codes_step,
                        double speed, int has_contact, double speed_floor) {
    const vbi_ctx *c0 = cs[live[0]];
    long nb = c0->nb, nc = c0->nc, nw = c0->nw, nf = c0->nf, ns = c0->n_stations, P = bw->P, nvf = nc * nf;
    const double *X = bw->SP + nvf * 3 * P;
    double resp[4 * P];
    for (long s = 0; s < ns; s++) {
        const double *sv = c0->station_vertical + s * nb, *sl = c0->station_lateral + s * nb;
        double *v = resp, *av = v + P, *l = av + P, *al = l + P;
        for (long t = 0; t < 4 * P; t++) resp[t] = 0.0;
        for (long n = 0; n < nb; n++) {
            const double *q = X + n * 3 * P, *a = q + 2 * P;
            double ev = sv[n], el = sl[n];
            _Pragma("omp simd")
            for (long t = 0; t < P; t++) { v[t] += ev * q[t]; av[t] += ev * a[t]; l[t] += el * q[t]; al[t] += el * a[t]; }
        }
        for (long j = 0; j < L; j++) if (!codes_step[j]) fold_station(cs[live[j]], s, v[j], av[j], l[j], al[j]);
    }
    double v = speed > speed_floor ? speed : speed_floor;
    long ni = c0->ni;
    double ci_p[5 * P], pq[4 * P], lam[ni * P], f11[P], f12[P], w[P], mask[P];
    for (long t = 0; t < 5 * P; t++) ci_p[t] = 0.0;
    double car_max[4 * P]; /* per lane: the car's largest |Q|, |ΣQ|, Q/P and unloading so far */
    for (long car = 0; car < nc; car++) {
        for (long t = 0; t < 4 * P; t++) car_max[t] = -INFINITY;
        long sy = c0->carbody_slot[2 * car], sz = c0->carbody_slot[2 * car + 1];
        const double *ay = bw->SP + ((car * nf + (sy >= 0 ? sy : 0)) * 3 + 2) * P;
        const double *az = bw->SP + ((car * nf + (sz >= 0 ? sz : 0)) * 3 + 2) * P;
        for (long j = 0; j < L; j++) if (!codes_step[j]) fold_carbody(cs[live[j]], car, az[j], ay[j]);
        /* the car's interface forces λ = D u − r as one panel product */
        memset(lam, 0, sizeof(double) * ni * P);
        bmm(bw, ni, 0, ni, 0, c0->d_ii + car * c0->d_stride, ni, 1, bw->U + car * ni * P, P, lam, P, P);
        for (long t = 0; t < ni * P; t++) lam[t] -= bw->R[car * ni * P + t];
        for (long k = 0; k < nw; k++) {
            long slot = car * nw + k;
            if (c0->ws_valid[slot] == 0.0) continue;
            if (has_contact)
                for (long j = 0; j < L; j++)
                    for (long m = 0; m < 5; m++) ci_p[m * P + j] = cs[live[j]]->ci[slot * 5 + m];
            wheelset_lanes(c0, slot, P, has_contact, f11, f12, w, mask);
            wheel_forces_lanes(c0, P, lam + 3 * k * P, ci_p, f11, f12, w, mask, v, has_contact, pq);
            fold_wheelset_lanes(P, P, pq, c0->wheel_p0 + slot * 2, has_contact, car_max);
        }
        for (long j = 0; j < L; j++) if (!codes_step[j]) fold_car_wheels(cs[live[j]], car, car_max, P, j);
    }
}

/* One step of the live samples cs[live[0..L)] after the shared kinematics and refresh;
 * codes_step[j] gets each one's code (0, 1 diverged, 3 flange climb); on success its new
 * state is column j of bw->SP (and its u, r of U and R; ci and z, as vbi_solve leaves them, in its own
 * buffers); a failed sample's state and u, r are in its own buffers. */
#ifdef MM_COLS8
/* dst[a · P + j0 + t] = src[t][a] for a < n and the samples t < 8 of a block (zero for t ≥ live): n rows of
 * vectors in 8 × 8 transposes, where a loop over the samples writes each row a double at a time */
static inline void panel_columns8(double *restrict dst, long P, long j0, long live, const double *const *src, long n) {
    for (long a0 = 0; a0 < n; a0 += 8) {
        long m = n - a0 < 8 ? n - a0 : 8;
        __mmask8 mk = (__mmask8)((1u << m) - 1);
        __m512d x[8];
        _Pragma("GCC unroll 8") for (long t = 0; t < 8; t++)
            x[t] = t < live ? _mm512_maskz_loadu_pd(mk, src[t] + a0) : _mm512_setzero_pd();
        v8_transpose(x);
        for (long l = 0; l < m; l++) _mm512_storeu_pd(dst + (a0 + l) * P + j0, x[l]);
    }
}
#endif

static void batch_solve(vbi_ctx **cs, const long *live, long L, batch_work *bw, double position, double speed,
                        double accel, double speed_ref, int has_contact, double divergence_limit, double speed_floor,
                        int *codes_step) {
    vbi_ctx *c0 = cs[live[0]];
    long nc = c0->nc, nf = c0->nf, ni = c0->ni, nb = c0->nb, nin = c0->nin, nw = c0->nw, rows = nf + ni;
    long nvf = nc * nf, ntot = nvf + nb, nrow = nc * ni, P = bw->P, nz = nw * 4;
    double a0 = c0->nm_gain[1];
    /* the last step's bridge state, sample innermost: the panel's bridge rows */
    bw->X = bw->SP + nvf * 3 * P;
    /* on-bridge interface rows */
    bw->non = 0;
    for (long a = 0; a < nrow; a++) if (c0->on_bridge[a / 3]) bw->on[bw->non++] = a;
    split_rows(bw, nrow);
    /* convective terms: Φ', Φ'' at each interface row interpolated once (A1, A2: (c i, N)), then
     * (Φ' q, Φ' v) and Φ'' q of every sample as two products over the on-bridge rows */
    double *A1 = bw->A6, *A2 = bw->A6 + nrow * nb, *C1 = bw->C6, *C2 = bw->C6 + nrow * 2 * P;
    const mode_runs *mr = &bw->mr;
    for (long k = 0; k < nc * nw; k++) {
        if (!c0->on_bridge[k]) continue;
        double x = position + c0->offsets[k];
        double t = x * c0->mode_scale + c0->mode_offset;
        if (t < 0.0) t = 0.0;
        if (t > (double)(c0->mode_n + 1)) t = (double)(c0->mode_n + 1);
        long i = (long)t;
        double f = t - (double)i;
        const double *b1 = c0->mode_d1_base + i * 3 * nb, *e1 = b1 + 3 * nb;
        const double *b2 = c0->mode_d2_base + i * 3 * nb, *e2 = b2 + 3 * nb;
        double *a1 = A1 + k * 3 * nb, *a2 = A2 + k * 3 * nb;
        /* each component's run of modes (runs_of), all the products read: the pass is bound by moving the
         * table rows, and the runs skip whole lines of them (interpolating only the modes each component
         * meets, scattered, saved nothing) */
        for (int comp = 0; comp < 3; comp++)
            for (long n = comp * nb + mr->lo[comp], end = comp * nb + mr->hi[comp]; n < end; n++) {
                a1[n] = b1[n] + f * (e1[n] - b1[n]);
                a2[n] = b2[n] + f * (e2[n] - b2[n]);
            }
        memset(C1 + k * 3 * 2 * P, 0, sizeof(double) * 3 * 2 * P);
        memset(C2 + k * 3 * P, 0, sizeof(double) * 3 * P);
    }
    /* the rows of X are (q, v, a) × P: q and v are its first 2 P columns, q its first P */
    bmm_rows(c0, bw, A1, bw->X, 3 * P, C1, 2 * P, 2 * P);
    bmm_rows(c0, bw, A2, bw->X, 3 * P, C2, P, P);
    for (long j = 0; j < L; j++) {
        vbi_ctx *c = cs[live[j]];
        for (long q = 0; q < bw->non; q++) {
            long a = bw->on[q];
            double s1q = C1[a * 2 * P + j], s1v = C1[a * 2 * P + P + j], s2q = C2[a * P + j];
            double *dst = c->track + a * 3;
            dst[1] += speed * s1q;
            dst[2] += 2.0 * speed * s1v + speed * speed * s2q + accel * s1q;
        }
    }
    /* Φ [q v a] */
    memset(bw->PS, 0, sizeof(double) * nrow * 3 * P);
    /* a row of PS is an interface row's (q, v, a) × P: (on rows, N) · (N, 3 P) */
    bmm_rows(c0, bw, c0->phi, bw->X, 3 * P, bw->PS, 3 * P, 3 * P);
    /* the cars' input vectors: each sample's as its single run builds it (padding zero), its state and Φ [q v a]
     * from the panels */
    long col_phi = 3 * nf, col_track = col_phi + 3 * ni, col_z = col_track + 3 * ni;
    for (long car = 0; car < nc; car++) {
        if (c0->cp_val) { /* (c, nin, P), the sample innermost: the state and Φ [q v a] rows straight from the panels */
            double *wt = bw->WT + car * nin * P;
            for (long f = 0; f < nf; f++)
                for (long k = 0; k < 3; k++)
                    memcpy(wt + (k * nf + f) * P, bw->SP + ((car * nf + f) * 3 + k) * P, sizeof(double) * P);
            memcpy(wt + col_phi * P, bw->PS + car * ni * 3 * P, sizeof(double) * ni * 3 * P);
#ifdef MM_COLS8
            if (P % 8 == 0) { /* each sample's track and z rows transposed in 8 × 8 blocks, the padding zero */
                for (long j0 = 0; j0 < P; j0 += 8) {
                    const double *tr[8], *zz[8];
                    for (long t = 0; t < 8; t++) {
                        const vbi_ctx *c = j0 + t < L ? cs[live[j0 + t]] : c0;
                        tr[t] = c->track + car * ni * 3; zz[t] = c->z + car * nz;
                    }
                    panel_columns8(wt + col_track * P, P, j0, L - j0, tr, 3 * ni);
                    panel_columns8(wt + col_z * P, P, j0, L - j0, zz, nz);
                }
                continue;
            }
#endif
            for (long j = 0; j < L; j++) {
                const double *tr = cs[live[j]]->track + car * ni * 3, *zz = cs[live[j]]->z + car * nz;
                for (long a = 0; a < 3 * ni; a++) wt[(col_track + a) * P + j] = tr[a];
                for (long a = 0; a < nz; a++) wt[(col_z + a) * P + j] = zz[a];
            }
            for (long col = col_track; col < nin; col++) for (long j = L; j < P; j++) wt[col * P + j] = 0.0;
            continue;
        }
        /* (c, P, nin): a row per sample (padding rows zero) */
        for (long j = 0; j < L; j++) {
            const vbi_ctx *c = cs[live[j]];
            double *wv = bw->WV + (car * P + j) * nin;
            const double *sp = bw->SP + car * nf * 3 * P + j, *ps = bw->PS + car * ni * 3 * P + j;
            for (long f = 0; f < nf; f++)
                for (long k = 0; k < 3; k++) wv[k * nf + f] = sp[(f * 3 + k) * P];
            for (long a = 0; a < ni * 3; a++) wv[col_phi + a] = ps[a * P];
            memcpy(wv + col_track, c->track + car * ni * 3, sizeof(double) * ni * 3);
            memcpy(wv + col_z, c->z + car * nz, sizeof(double) * nz);
        }
        memset(bw->WV + (car * P + L) * nin, 0, sizeof(double) * (P - L) * nin);
    }
    /* bridge history */
    for (long n = 0; n < nb; n++) {
        double h0 = c0->bridge_history[n], h1 = c0->bridge_history[nb + n], h2 = c0->bridge_history[2 * nb + n];
        for (long t = 0; t < P; t++)
            bw->HB[n * P + t] = h0 * bw->X[(n * 3) * P + t] + h1 * bw->X[(n * 3 + 1) * P + t] + h2 * bw->X[(n * 3 + 2) * P + t];
    }
    /* solve 1 */
    if (c0->cp_val) factored_car_products(c0, bw);
    else {
        car_products(c0, bw, 0, nin, bw->WV, 0);
        for (long car = 0; car < nc; car++) for (long a = 0; a < rows; a++) {
            double k = c0->w_const[car * c0->wc_stride + a];
            for (long t = 0; t < P; t++) bw->O[(car * rows + a) * P + t] += k;
        }
    }
    batch_r(c0, bw);
    memcpy(bw->SQ, bw->HB, sizeof(double) * nb * P);
    bmm_modes(c0, bw, c0->phi, bw->R, P, bw->SQ, P, P);
    binv(bw, c0->s_inv, nb, bw->SQ, bw->QB);
    batch_phi_times(c0, bw);
    batch_refine(c0, bw);
    batch_recover(c0, bw);
    /* one nonlinear iteration: the contact per sample */
    for (long j = 0; j < L; j++) codes_step[j] = 0;
    if (has_contact) {
        for (long j = 0; j < L; j++) {
            contact_view in = {bw->QF + j, bw->SP + j, bw->SP + P + j, bw->U + j, bw->PS + j, P, 3 * P, P, P};
            codes_step[j] = contact_at(cs[live[j]], &in, a0, speed, speed_ref, 1, speed_floor);
        }
        /* DZ (c, nz, P), the sample innermost: O += W's z columns · DZ car by car as panel products */
        memset(bw->DZ, 0, sizeof(double) * nz * nc * P);
        for (long j = 0; j < L; j++) {
            if (codes_step[j]) continue;
            vbi_ctx *c = cs[live[j]];
            for (long car = 0; car < nc; car++)
                for (long a = 0; a < nz; a++)
                    bw->DZ[(car * nz + a) * P + j] = c->z[car * nz + a]
                        - (c0->cp_val ? bw->WT[(car * nin + col_z + a) * P + j] : bw->WV[(car * P + j) * nin + col_z + a]);
        }
        for (long car = 0; car < nc; car++)
            bmm(bw, rows, 0, nz, 0, c0->w_matrix + car * c0->w_stride + col_z, nin, 1, bw->DZ + car * nz * P, P,
                bw->O + car * rows * P, P, P);
        batch_r(c0, bw);
    }
    batch_refine(c0, bw);
    batch_recover(c0, bw);
    /* divergence; a sample that failed keeps its state before the step */
    batch_diverged(bw, L, nvf, nb, divergence_limit, codes_step);
    for (long j = 0; j < L; j++) if (codes_step[j]) panel_store(cs[live[j]], bw, j);
    panel_newmark(c0, bw, 0, nvf, bw->QF);
    panel_newmark(c0, bw, nvf, ntot, bw->QB);
    if (L < P) /* the padding columns stay zero, as the first step's */
        for (long i = 0; i < 3 * ntot; i++) memset(bw->SP + i * P + L, 0, sizeof(double) * (P - L));
}

/* The time loop of a lockstep batch: ns crossings that share train, bridge and speed
 * history and differ in their irregularity (each its own track table).  cs[0] owns the
 * mode shapes, their on-bridge flags and the inverse of S, which every other
 * context points at, and every context is bound to the same condensed matrices: one
 * position update, one Φ gather and one refresh serve all, and the products of the
 * solves are done for all live samples at once (batch_solve).
 * Arguments as vbi_advance (no external track); codes (in/out, ns): 0 for a live
 * sample, else the code it failed with (its state stays as before that step, the
 * others go on); a failed sample 0 still provides the shared kinematics; counts (out, 3): steps
 * done, rows written, and 1 where the products were shared (0: the samples were stepped one by
 * one, since their contexts differ or no work memory was to be had); track_lanes: NULL (each sample's own
 * table, sample after sample), or the samples' track tables, which must share one grid, side by side,
 * (track_n + 2, ns, 9), each row of all samples contiguous.
 * Returns the number of samples that failed in this call. */
long vbi_advance_batch(vbi_ctx **cs, long ns, long n, double dt, const double *speeds, long refresh_steps,
                       double speed_ref, int has_contact, double divergence_limit, double speed_floor, long every,
                       long phase, long row0, long row_cap, double *scal, long *counts, long *codes,
                       const double *track_lanes) {
    vbi_ctx *c0 = cs[0];
    int shared = ns > 1;
    for (long s = 1; s < ns && shared; s++) {
        const vbi_ctx *c = cs[s];
        shared = c->w_matrix == c0->w_matrix && c->w_const == c0->w_const && c->g_fi == c0->g_fi
                 && c->d_ii == c0->d_ii && c->bridge_diag == c0->bridge_diag && c->bridge_history == c0->bridge_history
                 && c->nm_update == c0->nm_update && c->nm_gain == c0->nm_gain && c->phi == c0->phi
                 && c->s_inv == c0->s_inv && c->piv == c0->piv && c->on_bridge == c0->on_bridge
                 && c->w_stride == c0->w_stride && c->wc_stride == c0->wc_stride && c->g_stride == c0->g_stride
                 && c->d_stride == c0->d_stride && c->cp_val == c0->cp_val && c->t_solve == c0->t_solve
                 && same_support(c0, c);
    }
    if (!shared)
        return advance_batch_each(cs, ns, n, dt, speeds, refresh_steps, speed_ref, has_contact, divergence_limit,
                                  speed_floor, every, phase, row0, row_cap, scal, counts, codes);
    long nc = c0->nc, nf = c0->nf, ni = c0->ni, nb = c0->nb, nin = c0->nin, nw = c0->nw, rows = nf + ni;
    long nrow = nc * ni, nvf = nc * nf, ntot = nvf + nb;
    batch_work bw;
    bw.mr = runs_of(c0); /* the samples' (same_support) */
    bw.pw = ns > 4 ? 8 : 4;
    bw.ntot = ntot;
    long pmax = (ns + bw.pw - 1) / bw.pw * bw.pw;
    long doubles = ntot * 3 * pmax + nrow * 3 * pmax + nin * nc * pmax + rows * nc * pmax + 3 * nrow * pmax
                   + 4 * nb * pmax + nvf * pmax + 4 * nw * nc * pmax + 2 * nrow * nb + nrow * 3 * pmax
                   + nin * nc * pmax + rows * pmax;
    double *work = malloc(sizeof(double) * (size_t)doubles);
    long *ints = malloc(sizeof(long) * (size_t)(nrow + 2 * ns + 9 * nrow + 9 * nb));
    int *cstep = malloc(sizeof(int) * (size_t)ns);
    if (!work || !ints || !cstep) {
        free(work); free(ints); free(cstep);
        return advance_batch_each(cs, ns, n, dt, speeds, refresh_steps, speed_ref, has_contact, divergence_limit,
                                  speed_floor, every, phase, row0, row_cap, scal, counts, codes);
    }
    double *p = work;
    bw.SP = p; p += ntot * 3 * pmax; bw.PS = p; p += nrow * 3 * pmax; bw.WV = p; p += nin * nc * pmax;
    bw.O = p; p += rows * nc * pmax; bw.R = p; p += nrow * pmax; bw.T = p; p += nrow * pmax; bw.U = p; p += nrow * pmax;
    bw.HB = p; p += nb * pmax; bw.QB = p; p += nb * pmax; bw.DQ = p; p += nb * pmax; bw.SQ = p; p += nb * pmax; bw.QF = p; p += nvf * pmax;
    bw.DZ = p; p += 4 * nw * nc * pmax; bw.A6 = p; p += 2 * nrow * nb; bw.C6 = p; p += nrow * 3 * pmax;
    bw.WT = p; p += nin * nc * pmax; bw.Y = p;
    bw.on = ints; long *live = ints + nrow;
    bw.onc = live + 2 * ns; bw.grows = bw.onc + nrow; bw.gmodes = bw.grows + 8 * nrow;
    bw.ik = bw.gmodes + nb;
    support_lists(c0, &bw);
    inverse_lists(c0, &bw);
    int peaks_shared = 1;
    for (long s = 1; s < ns && peaks_shared; s++) peaks_shared = same_peak_inputs(c0, cs[s]);
    double time = scal[0], position = scal[1], speed = scal[2];
    long since = (long)scal[3]; int s_inv_valid = scal[4] != 0.0;
    long row = row0, k = 0, failed = 0, L = 0;
    int loaded = 0, stepped = 0; /* whether the panels hold the states of live[0..L), and a step of them */
    for (; k < n; k++) {
        double v = speeds[k];
        double accel = (v - speed) / dt;
        double pos = position + 0.5 * dt * (speed + v);
        int refresh = !s_inv_valid || since >= refresh_steps;
        if (!loaded) {
            L = 0;
            for (long s = 0; s < ns; s++) if (!codes[s]) live[L++] = s;
            if (L > 0) {
                bw.P = (L + bw.pw - 1) / bw.pw * bw.pw;
                panel_load(cs, live, L, &bw);
            }
            loaded = 1; stepped = 0;
        }
        mode_shapes(c0, &bw.mr, pos, v);
        if (L > 0 && !batch_track_state(cs, live, L, pos, v, accel, track_lanes, ns))
            for (long j = 0; j < L; j++) track_state(cs[live[j]], pos, v, accel);
        if (refresh) {
            s_inv_valid = vbi_refresh(c0) == 0;
            inverse_lists(c0, &bw);
            since = 0;
        }
        since += 1;
        if (!s_inv_valid) {
            for (long s = 0; s < ns; s++) if (!codes[s]) { codes[s] = 2; failed++; }
            break;
        }
        int capture = (phase + k + 1) % every == 0;
        if (L > 0) batch_solve(cs, live, L, &bw, pos, v, accel, speed_ref, has_contact, divergence_limit, speed_floor, cstep);
        stepped = 1;
        int any_failed = 0;
        for (long j = 0; j < L; j++) if (cstep[j]) { codes[live[j]] = cstep[j]; failed++; any_failed = 1; }
        if (L > 0 && peaks_shared) batch_peaks(cs, live, L, &bw, cstep, v, has_contact, speed_floor);
        for (long j = 0; j < L; j++) {
            vbi_ctx *c = cs[live[j]];
            if (cstep[j]) continue;
            /* a sample's own buffers are written only where they are read: here, after a failure (the panels
             * are laid out anew for the samples left) and at the end of the call */
            int store = !peaks_shared || any_failed;
            if (store) panel_store(c, &bw, j);
            if (!peaks_shared) peaks_update(c, v, has_contact, speed_floor);
            if (capture) { c->rec_time[row] = time + dt; c->rec_position[row] = pos; c->rec_speed[row] = v; }
        }
        if (capture && L > 0) {
            if (any_failed) { /* the failed samples keep their state before the step: only the others' rows */
                for (long j = 0; j < L; j++) if (!cstep[j]) vbi_capture(cs[live[j]], row);
            } else batch_capture(cs, live, L, &bw, row);
        }
        if (any_failed) loaded = 0;
        time += dt; position = pos; speed = v;
        if (capture) {
            row++;
            if (row >= row_cap) { k++; break; }
        }
    }
    if (loaded && stepped) /* the latest states of the live samples (after a failure they were stored at once) */
        for (long j = 0; j < L; j++) panel_store(cs[live[j]], &bw, j);
    free(work); free(ints); free(cstep);
    scal[0] = time; scal[1] = position; scal[2] = speed; scal[3] = (double)since; scal[4] = s_inv_valid ? 1.0 : 0.0;
    counts[0] = k; counts[1] = row - row0; counts[2] = 1;
    return failed;
}
