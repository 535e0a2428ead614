/* The agent step after the decoder (aifpaper.agent.Agent.step, docs/model.md) in C, every output bit for bit.

Each value is computed as the torch code computes it: the same IEEE float32 operations on the same values in the
same order (built with -ffp-contract=off and without -ffast-math). The angles go through the same 4-lane Sleef
atan2 that ATen's AVX2 kernels call (its address is handed over once, aif_agent_atan2), in float64, times
180 / pi in float64 and rounded to float32 as camera.atan_deg. Agents are independent: agent b's outputs are a
function of its own row only.

Covers the built-in intention modes (0 closest, 1 mean) and action rules (0 attended, 1 largest_error,
2 smallest_error, 3 mean); the caller keeps the torch code for anything else. */

#include <immintrin.h>
#include <math.h>
#include <stdint.h>
#include <string.h>

#define MAX_K 8
#define MAX_D 64
#define M_180_PI 57.295779513082320876798154814105170332405472466564

typedef __m256d (*atan2_d4)(__m256d, __m256d);
static atan2_d4 sleef_atan2;

void aif_agent_atan2(void *fn) { sleef_atan2 = (atan2_d4)fn; }

/* out[i] = degrees(atan2(x[i], f)) rounded to float32, four lanes at a time (the last block zero-padded). */
static void atan_deg(const float *x, int n, double f, float *out) {
    __m256d fv = _mm256_set1_pd(f);
    for (int i = 0; i < n; i += 4) {
        double y[4] = {0, 0, 0, 0}, r[4];
        for (int l = 0; l < 4 && i + l < n; l++) y[l] = (double)x[i + l];
        _mm256_storeu_pd(r, sleef_atan2(_mm256_loadu_pd(y), fv));
        for (int l = 0; l < 4 && i + l < n; l++) out[i + l] = (float)(r[l] * M_180_PI);
    }
}

/* The index of the first largest (sign 1) or smallest (sign -1) of n values; a NaN counts as beyond every
   number, the first NaN wins (torch's argmax and argmin). */
static int64_t arg_extreme(const float *v, int64_t n, int64_t stride, int sign) {
    int64_t best = 0;
    for (int64_t i = 0; i < n; i++) {
        float x = v[i * stride];
        if (isnan(x)) return i;
        if (i && (sign > 0 ? x > v[best * stride] : x < v[best * stride])) best = i;
    }
    return best;
}

typedef float f8 __attribute__((vector_size(32)));
typedef int32_t i8 __attribute__((vector_size(32)));
typedef float f8u __attribute__((vector_size(32), aligned(4), may_alias));
typedef int32_t i8u __attribute__((vector_size(32), aligned(4), may_alias));

/* Whether none of n floats is NaN or infinite: their exponent bits tested 8 at a time, without a branch per
   value (the decoder's prediction is 3 x 32 x 32 floats per agent). */
static int finite_all(const float *x, int64_t n) {
    const int32_t EXP = 0x7f800000;
    i8 bad = {0};
    int64_t i = 0;
    for (; i + 8 <= n; i += 8) bad |= (*(const i8u *)(x + i) & EXP) == EXP;
    int32_t tail = 0;
    for (; i < n; i++) tail |= !isfinite(x[i]);
    for (int l = 0; l < 8; l++) tail |= bad[l];
    return !tail;
}

/* The row of a focus set nearest to z (Eq. 3.15) as torch's argmin of the squared distances finds it: the first
   smallest, or the first NaN. The set is stored latent-major (set[l * stride + n], n < N), so 8 rows' distances
   are summed at once, each lane (0 + e_0^2) + e_1^2 + ... in latent order like the torch code. Lane q keeps the
   first smallest of the rows it saw; the lanes' (distance, row) pairs then give the first smallest overall. */
static int64_t closest_row(const float *z, int L, const float *set, int64_t stride, int64_t N) {
    f8 best_d2 = {0};
    i8 best = {0}, at = {0, 1, 2, 3, 4, 5, 6, 7};
    const f8 zero = {0};
    int64_t n = 0;
    for (; n + 8 <= N; n += 8, at += 8) {
        f8 d2 = zero;
        for (int l = 0; l < L; l++) {
            f8 e = z[l] - *(const f8u *)(set + l * stride + n);
            d2 = d2 + e * e;
        }
        int nan = _mm256_movemask_ps((__m256)(d2 != d2));
        if (nan) return n + __builtin_ctz(nan);
        i8 take = n ? d2 < best_d2 : ~(i8){0};
        best_d2 = (f8)(((i8)d2 & take) | ((i8)best_d2 & ~take));
        best = (at & take) | (best & ~take);
    }
    int64_t row = 0;
    float row_d2 = 0.0f;
    if (n) {  /* the lanes' first smallest: the smallest distance, the lowest row among equal ones */
        row = best[0], row_d2 = best_d2[0];
        for (int q = 1; q < 8; q++)
            if (best_d2[q] < row_d2 || (best_d2[q] == row_d2 && best[q] < row)) row = best[q], row_d2 = best_d2[q];
    }
    for (; n < N; n++) {  /* the rows past the last 8 */
        float d2 = 0.0f;
        for (int l = 0; l < L; l++) {
            float e = z[l] - set[l * stride + n];
            d2 = d2 + e * e;
        }
        if (isnan(d2)) return n;
        if (n == 0 || d2 < row_d2) row = n, row_d2 = d2;
    }
    return row;
}

enum { MODE_CLOSEST, MODE_MEAN };
enum { RULE_ATTENDED, RULE_LARGEST, RULE_SMALLEST, RULE_MEAN };

/* One step of B agents with K objects, L latents (D = K + 2 + L) and focus sets padded to N rows.

   In: mu (B, 2, D) [mu, mu'], s (B, K + 2) needs and proprioception, jte (B, L) J_D^T e_v, vjp_scale (B,) or
   NULL, pred (B, npred) the decoder's prediction (its finiteness only), focus (L, K, N) the K sets padded
   with inf to N rows, latent-major (FocusSets.latent_major), fmean
   (K, L), mode (B,) int64 (MODE_*), timer (B,) bool, next_timer (B,) int64, bj (B, D) row j of B, kf (B,),
   pi (B, D), cvu (2,) = (cv, cu), half (2,) = (W/2, -W/2), rule (B,) int64 (RULE_*), prop (B,) or NULL (no
   proprioceptive action factor), dt (B,), amax (B,), a (B, 2), noise (B, 2), diverged (B,) bool, dstep and
   dwhat (B,) int64, step_no.

   Out: mu_out (B, 2, D), a_out (B, 2), cmd (B, 2), h (B, K, D), j (B,), rows (B, K) int64, du_i and du_v
   (B, 2K), div_out (B,) bool, dstep_out and dwhat_out (B,) int64. Returns 0, or -1 for sizes out of range. */
int aif_agent_step(int64_t B, int K, int L, int64_t N, int64_t npred, double f, int64_t step_no,
                   const float *mu, const float *s, const float *jte, const float *vjp_scale, const float *pred,
                   const float *focus, const float *fmean, const int64_t *mode,
                   const uint8_t *timer, const int64_t *next_timer, const float *bj, const float *kf,
                   const float *pi, const float *cvu, const float *half, const int64_t *rule, const float *prop,
                   const float *dt, const float *amax, const float *a, const float *noise, const uint8_t *diverged,
                   const int64_t *dstep, const int64_t *dwhat, float *mu_out, float *a_out, float *cmd, float *h,
                   int64_t *j_out, int64_t *rows, float *du_i, float *du_v, uint8_t *div_out, int64_t *dstep_out,
                   int64_t *dwhat_out) {
    const int K2 = K + 2, D = K + 2 + L;
    if (K < 1 || K > MAX_K || L < 2 * K || D > MAX_D || N < 1 || !sleef_atan2) return -1;
    for (int64_t b = 0; b < B; b++) {
        const float *m0 = mu + b * 2 * D, *m1 = m0 + D, *z = m0 + K2, *sb = s + b * K2, *pib = pi + b * D;
        const float *bjb = bj + b * D, dtb = dt[b];
        float *hb = h + b * K * D;
        int64_t *rb = rows + b * K;

        /* 2. intentions: (v, u) of each object in pixels, the angles that centre it, h_n, h_p and h_v */
        float x[2 * MAX_K], ang[2 * MAX_K];
        for (int i = 0; i < K; i++) {
            float pv = half[0] * (z[2 * i + 1] + 1.0f), pu = half[0] * (z[2 * i] + 1.0f);  // latent_to_pixels
            x[2 * i] = (pv - cvu[0]) * 1.0f;  // the torch code's signs (1, -1): pitch from v, yaw from -u
            x[2 * i + 1] = (pu - cvu[1]) * -1.0f;
        }
        atan_deg(x, 2 * K, f, ang);
        for (int i = 0; i < K; i++) {
            float *hi = hb + i * D;
            for (int d = 0; d < K; d++) hi[d] = m0[d];  // Eq. 3.12
            hi[K] = m0[K] + ang[2 * i];  // Eq. 3.13
            hi[K + 1] = m0[K + 1] + ang[2 * i + 1];
            if (mode[b] == MODE_CLOSEST) {  // Eq. 3.15: squared distances summed latent by latent
                const float *set = focus + (int64_t)i * N;
                rb[i] = closest_row(z, L, set, (int64_t)K * N, N);
                for (int l = 0; l < L; l++) hi[K2 + l] = set[l * (int64_t)K * N + rb[i]];
            } else {  // Eq. 3.14
                rb[i] = -1;
                memcpy(hi + K2, fmean + i * L, sizeof(float) * L);
            }
        }

        /* 3. attention j and 4.-7. the errors and the belief's derivatives */
        int64_t j = timer[b] ? next_timer[b] : arg_extreme(m0, K, 1, 1);
        j_out[b] = j;
        float eps[MAX_D], mu_dot[MAX_D], mu1_dot[MAX_D];
        const float kfb = kf[b];
        for (int d = 0; d < D; d++) {
            float e = d < K2 ? sb[d] - m0[d] : (vjp_scale ? jte[b * L + d - K2] * vjp_scale[b] : jte[b * L + d - K2]);
            eps[d] = pib[d] * e;  // Eq. 3.10
            mu_dot[d] = m1[d] + eps[d];  // Eq. 3.9
            float sum = 0.0f;
            for (int i = 0; i < K; i++) {
                float gamma = (j == i ? 1.0f : 0.0f) * bjb[d];  // Eq. 3.11
                float E_f = m1[d] - kfb * (hb[i * D + d] - m0[d]);  // Eq. 3.5, 3.6, 3.8
                float gE = gamma * E_f;
                sum = i ? sum + gE : gE;
            }
            mu1_dot[d] = -sum;  // Eq. 3.9
        }

        /* 8. the action: the rule's latent gradient, its angles, and the proprioceptive term */
        const float *ev = eps + K2;
        float g[2];
        if (rule[b] == RULE_MEAN) {
            g[0] = ev[0], g[1] = ev[1];
            for (int i = 1; i < K; i++) g[0] = g[0] + ev[2 * i], g[1] = g[1] + ev[2 * i + 1];
            g[0] = g[0] / (float)K, g[1] = g[1] / (float)K;
        } else {
            int64_t k = j;
            if (rule[b] == RULE_LARGEST || rule[b] == RULE_SMALLEST) {
                float size[MAX_K];
                for (int i = 0; i < K; i++) size[i] = ev[2 * i] * ev[2 * i] + ev[2 * i + 1] * ev[2 * i + 1];
                k = arg_extreme(size, K, 1, rule[b] == RULE_LARGEST ? 1 : -1);
            }
            g[0] = ev[2 * k], g[1] = ev[2 * k + 1];
        }
        float gx[2] = {g[1] * half[0], g[0] * half[1]}, angv[2];
        atan_deg(gx, 2, f, angv);
        float *ab = a_out + b * 2;
        for (int c = 0; c < 2; c++) {
            float e_a = prop ? prop[b] * eps[K + c] : eps[K + c];
            float a_dot = dtb * angv[c] - dtb * e_a;  // Eq. 3.1
            float v = a[b * 2 + c] + dtb * a_dot, lo = -amax[b], hi = amax[b];
            ab[c] = v < lo ? lo : (v > hi ? hi : v);  // torch.clamp: a NaN stays NaN
            cmd[b * 2 + c] = sb[K + c] + dtb * (ab[c] + noise[b * 2 + c]);
        }
        for (int l = 0; l < 2 * K; l++) {
            du_i[b * 2 * K + l] = dtb * m1[K2 + l];
            du_v[b * 2 * K + l] = dtb * ev[l];
        }

        /* 9. Euler integration */
        float *o0 = mu_out + b * 2 * D, *o1 = o0 + D;
        for (int d = 0; d < D; d++) {
            o0[d] = m0[d] + dtb * mu_dot[d];
            o1[d] = m1[d] + dtb * mu1_dot[d];
        }

        /* divergence: the first non-finite quantity in data flow (prediction, mu, a) of a newly diverged agent */
        int bad[3] = {!finite_all(pred + b * npred, npred), !finite_all(o0, 2 * D), !finite_all(ab, 2)};
        int any = bad[0] || bad[1] || bad[2], fresh = any && !diverged[b];
        div_out[b] = diverged[b] || fresh;
        dstep_out[b] = fresh ? step_no : dstep[b];
        dwhat_out[b] = fresh ? (bad[0] ? 0 : (bad[1] ? 1 : 2)) : dwhat[b];
    }
    return 0;
}

/* closest_row for B beliefs z (B, L) and K focus sets given latent-major, focus (L, K, N): rows (B, K) int64,
   what the step computes in the closest mode (intentions.closest_rows by torch; tests/test_agent.py). */
void aif_closest_rows(int64_t B, int K, int L, int64_t N, const float *z, const float *focus, int64_t *rows) {
    for (int64_t b = 0; b < B; b++)
        for (int i = 0; i < K; i++)
            rows[b * K + i] = closest_row(z + b * L, L, focus + (int64_t)i * N, (int64_t)K * N, N);
}
