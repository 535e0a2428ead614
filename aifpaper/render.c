/* The hull renderer of aifpaper.render in C: render(hull=True) in float32 on the CPU, every image bit for bit.

Every value is computed as render's torch code computes it: the same IEEE float32 operations on the same values in
the same order. A matrix product over 3 terms is (x0 y0 + x1 y1) + x2 y2, each product rounded, as the pinned MKL
branch and ATen's small batched products compute it (the build has -ffp-contract=off: no fused multiply-add, and
no -ffast-math: nothing is reordered). What differs is only which pixels are looked at: a ball's plane test runs
on the pixels whose ray's line meets its circumscribed sphere, as render's candidates, and no others.

Layout: B frames of K balls and P pixels, F hull planes. Inputs are C-contiguous float32. */

#include <math.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

/* b_k(p) = the distance along unit ray p to the point nearest ball k's centre oc_k (camera frame). */
static float along(const float *oc, const float *unitT, int64_t P, int64_t p) {
    return (oc[0] * unitT[p] + oc[1] * unitT[P + p]) + oc[2] * unitT[2 * P + p];
}

typedef float f4 __attribute__((vector_size(16))); /* 4 lanes: SSE2, which every x86-64 has, and NEON */
typedef int32_t m4 __attribute__((vector_size(16)));
typedef float f4u __attribute__((vector_size(16), aligned(4), may_alias));

static inline f4 load4(const float *p) { return *(const f4u *)p; }
static inline f4 pick(m4 m, f4 a, f4 b) { return (f4)((m & (m4)a) | (~m & (m4)b)); } /* a where m, else b */

/* The depth of ray d's entry into ball k's hull (R the frame's rotation, num the planes' offsets for this ball),
   INFINITY where the ray misses it or enters outside (near, far). The planes go 4 at a time (each lane the
   scalar arithmetic of one plane, the division included), the rest one by one. The entry is the largest front
   plane's t and the exit the smallest back plane's t, whatever order the planes are taken in; only a zero's
   sign could depend on it, and +0 and -0 compare equal in every test below and in the choice of a ball. */
static float slab(const float *R, const float *d, const float *n, const float *num, int F, float near, float far) {
    float dw[3];
    for (int i = 0; i < 3; i++)
        dw[i] = (R[3 * i] * d[0] + R[3 * i + 1] * d[1]) + R[3 * i + 2] * d[2];  // R d: the ray in the world
    const f4 zero = {0};
    f4 enter4 = zero - INFINITY, leave4 = zero + INFINITY;
    m4 outside4 = {0};
    int f = 0;
    for (; f + 4 <= F; f += 4) {
        f4 nd = (dw[0] * load4(n + f) + dw[1] * load4(n + F + f)) + dw[2] * load4(n + 2 * F + f);
        f4 nm = load4(num + f), t = nm / nd;
        m4 front = nd < zero, back = nd > zero;
        enter4 = pick(front & (t > enter4), t, enter4);
        leave4 = pick(back & (t < leave4), t, leave4);
        outside4 |= ~front & ~back & ~(nm >= zero);
    }
    float enter = -INFINITY, leave = INFINITY;
    for (int l = 0; l < 4; l++) {
        if (enter4[l] > enter) enter = enter4[l];
        if (leave4[l] < leave) leave = leave4[l];
        if (outside4[l]) leave = -INFINITY;
    }
    for (; f < F; f++) {
        float nd = (dw[0] * n[f] + dw[1] * n[F + f]) + dw[2] * n[2 * F + f];
        float t = num[f] / nd;
        if (nd < 0) {
            if (t > enter) enter = t;  // a front plane: the latest entry
        } else if (nd > 0) {
            if (t < leave) leave = t;  // a back plane: the earliest exit
        } else if (!(num[f] >= 0)) {
            leave = -INFINITY;  // parallel to the plane (or NaN) and outside it
        }
    }
    return (enter <= leave && enter > near && enter < far) ? enter : INFINITY;
}

/* Images out (B, 3, P) of K balls: oc (B, K, 3) centres in the camera frames, rel (B, K, 3) centres minus the
   eye (world frame), R (B, 3, 3) rotations, r (K,) radii, unitT (3, P) unit rays, d (P, 3) rays with forward
   component 1, n (3, F) plane normals and h (F,) offsets of the unit hull, lut (K + 1, 3) colours (the last the
   background). shortcut: take render's sure hits (a ray that only one ball's circumscribed sphere meets, which
   meets its inscribed sphere of radius hmin r, of a ball wholly between near and far) without the plane test,
   as render does from SHORTCUT_RAYS rays. Returns 0, or -1 where scratch memory ran out. */
int aif_render(int64_t B, int K, int64_t P, int F, int shortcut, const float *oc, const float *rel, const float *R,
               const float *r, const float *unitT, const float *d, const float *n, const float *h, float hmin,
               float near, float far, const float *lut, float *out) {
    float *b2 = malloc(sizeof(float) * (size_t)(K * P));  // b^2 of each (ball, pixel)
    float *num = malloc(sizeof(float) * (size_t)(K * F));  // r h + n . (c - eye) of each (ball, plane)
    unsigned char *count = malloc((size_t)P);             // the balls whose line test each pixel passes
    int ok = b2 && num && count;
    for (int64_t fr = 0; ok && fr < B; fr++) {
        const float *ocf = oc + fr * K * 3, *relf = rel + fr * K * 3, *Rf = R + fr * 9;
        float c[8], inner[8];
        int safe[8];
        for (int p = 0; p < P; p++) count[p] = 0;
        for (int k = 0; k < K; k++) {
            const float *o = ocf + 3 * k, *e = relf + 3 * k;
            float oo = (o[0] * o[0] + o[1] * o[1]) + o[2] * o[2];
            float hr = hmin * r[k];
            c[k] = oo - r[k] * r[k];
            inner[k] = oo - hr * hr;
            safe[k] = (o[0] - r[k] > near) && (o[0] + r[k] < far);
            for (int f = 0; f < F; f++)
                num[k * F + f] = r[k] * h[f] + ((e[0] * n[f] + e[1] * n[F + f]) + e[2] * n[2 * F + f]);
            float *bk = b2 + k * P;
            for (int64_t p = 0; p < P; p++) {
                float bp = along(o, unitT, P, p);
                bk[p] = bp * bp;
                count[p] += bk[p] >= c[k];
            }
        }
        float *img = out + fr * 3 * P;
        for (int ch = 0; ch < 3; ch++)
            for (int64_t p = 0; p < P; p++) img[ch * P + p] = lut[K * 3 + ch];  // the background everywhere
        for (int64_t p = 0; p < P; p++) {
            if (p % 8 == 0 && p + 8 <= P) {  // 8 pixels that no ball's line test passed: background, as drawn
                uint64_t none;
                memcpy(&none, count + p, 8);
                if (!none) {
                    p += 7;
                    continue;
                }
            }
            if (!count[p]) continue;
            int best = K;  // the background
            float near_k = INFINITY;
            for (int k = 0; k < K; k++) {
                float bb = b2[k * P + p];
                if (!(bb >= c[k])) continue;
                float depth;
                if (shortcut && safe[k] && count[p] == 1 && bb >= inner[k])
                    depth = 1.0f;  // render's sure hit: the only ball here, so its depth is not compared
                else
                    depth = slab(Rf, d + 3 * p, n, num + k * F, F, near, far);
                if (depth < near_k) near_k = depth, best = k;  // a tie keeps the lower index
            }
            if (best < K)
                for (int ch = 0; ch < 3; ch++) img[ch * P + p] = lut[best * 3 + ch];
        }
    }
    free(b2);
    free(num);
    free(count);
    return ok ? 0 : -1;
}
