/* Forward pass and vector-Jacobian product of aifpaper's HeatmapDecoder in one pass, without autograd.
 *
 * The decoder (aifpaper/vae/compact.py): latents z = (u_0, v_0, ..., u_{K-1}, v_{K-1}, f_0, ..., f_{F-1});
 * the input channels at pixel (row j, column i) are K Gaussian heatmaps heat_k = ex_k[i] * ey_k[j] with
 * ex_k[i] = exp(c (gu[i] - u_k)^2), ey_k[j] = exp(c (gv[j] - v_k)^2), c = -1 / (2 s^2); the F free latents as
 * constant maps; the coordinate maps xm[i] and ym[j]. A per-pixel MLP (C = K + F + 2 -> D -> D -> 3, ReLU
 * between) gives the raw RGB prediction P. With e = image - P the kernel returns P and g = J^T e.
 *
 * One block is one image row of 32 pixels (V vectors of LANES lanes). A block's hidden activations live in
 * small arrays that stay in L1. Every layer but the first runs as register tiles of g output channels x t
 * vectors (`tile`), with the weights broadcast and the activations read from L1: 12 accumulators hide the
 * latency of two FMA ports, as 8 do not. A tile's shape changes the order of no sum: each output is its init
 * plus its terms in input order. Every batch row is computed alone, by the same code in the same order, so a
 * row's bits depend neither on the batch size nor on the row's position. Plain C with GCC vector extensions;
 * the compiler flags (fused.py) pick the ISA, and with it the vector width, and turn a * b + c into fused
 * multiply-adds.
 */

#include <float.h>
#include <math.h>
#include <stdint.h>

#if defined(__AVX512F__)
#define LANES 16 /* 32 registers of 16 floats: tiles of 8 channels x 2 vectors, 16 accumulators */
#define GROUP 8
#define SPAN 2
#else
#define LANES 8 /* AVX2: 16 registers of 8 floats: tiles of 3 channels x 4 vectors, 12 accumulators */
#define GROUP 3
#define SPAN 4
#if !defined(__AVX__)
#undef LANES
#define LANES 4 /* SSE2, NEON: 4 floats, a block row is 8 vectors, tiled as two halves of 4 */
#endif
#endif

enum {
    SIDE = 32,         /* image side, pixels */
    PIX = SIDE * SIDE, /* pixels per channel */
    W = LANES,         /* lanes per vector */
    V = SIDE / W,      /* vectors per block (image row) */
    T = SPAN,          /* vectors per register tile of a D x D layer */
    D = 32,            /* hidden width */
    G = GROUP,         /* output channels per register tile of a D x D layer (the last group may be narrower) */
    MAXK = 8,          /* most objects */
    MAXF = 8,          /* most free latents */
    HEAD = 144,        /* floats before the first layer in the packed weights */
    TG = 8,            /* most channels of a tile */
    TT = 4,            /* most vectors of a tile */
    REM_T = V < 4 ? V : 4, /* vectors per tile of the last, narrower group of a D x D layer */
    OUT_T = V < 4 ? V : 4, /* vectors per tile of the output layer (3 channels) */
    IN_T = V < 2 ? V : 2,  /* vectors per tile into the input channels (4 channels) */
};

typedef float vec __attribute__((vector_size(4 * LANES)));
typedef float vecu __attribute__((vector_size(4 * LANES), aligned(4), may_alias));
typedef int32_t mask __attribute__((vector_size(4 * LANES)));

static inline vec load(const float *p) { return *(const vecu *)p; }
static inline void store(float *p, vec x) { *(vecu *)p = x; }
static inline vec keep(vec x, mask m) { return (vec)((mask)x & m); } /* x where m, else +0 */

static inline float total(const vec x[V]) /* the vectors added in order, then their lanes left to right */
{
    vec s = x[0];
    for (int v = 1; v < V; v++)
        s += x[v];
    float t = 0.0f;
    for (int l = 0; l < W; l++)
        t += s[l];
    return t;
}

/* The packed weights (aif_pack), read in place. */
struct net {
    int K, F;
    float c, s2inv; /* -1 / (2 s^2) and 1 / s^2, latent units^-2 */
    const float *gu, *gv, *xm, *ym;
    const float *w1;  /* [C][D]: the first layer, channel-major */
    const float *b1;  /* [D] */
    const float *p2f; /* W2 by groups of G rows: the group at c0 holds [D][g] at c0 D, [i][r] = W2[c0 + r][i] */
    const float *b2;  /* [D] */
    const float *p2b; /* the transpose of W2 alike: [o][r] = W2[o][c0 + r] */
    const float *w3;  /* [3][D] */
    const float *b3;  /* [3] */
    const float *w3t; /* [D][3]: w3t[c][o] = W3[o][c] */
    const float *w1t; /* [D][K + F]: w1t[c][ch] = W1[c][ch], the channels that depend on z */
};

int64_t aif_packed_size(int K, int F)
{
    return HEAD + (int64_t)(K + F + 2) * D + D + D * D + D + D * D + 3 * D + 3 + 3 * D + (int64_t)(K + F) * D;
}

static struct net view(const float *p, int K, int F)
{
    struct net n = {K, F, p[0], p[1], p + 16, p + 48, p + 80, p + 112, 0, 0, 0, 0, 0, 0, 0};
    n.w1 = p + HEAD;
    n.b1 = n.w1 + (K + F + 2) * D;
    n.p2f = n.b1 + D;
    n.b2 = n.p2f + D * D;
    n.p2b = n.b2 + D;
    n.w3 = n.p2b + D * D;
    n.b3 = n.w3 + 3 * D;
    n.w3t = n.b3 + 3;
    n.w1t = n.w3t + 3 * D;
    return n;
}

/* Pack a decoder's weights (PyTorch layouts, row-major) into out[aif_packed_size(K, F)]. s2 = exp(2 log_s);
 * gu, gv: [32] pixel centres (latent units); xm, ym: [32] coordinate-map values; w1 [D][C]; w2 [D][D];
 * w3 [3][D]. Returns 0, or -1 when K or F is out of range. */
int aif_pack(int K, int F, float s2, const float *gu, const float *gv, const float *xm, const float *ym,
             const float *w1, const float *b1, const float *w2, const float *b2, const float *w3, const float *b3,
             float *out)
{
    if (K < 1 || K > MAXK || F < 0 || F > MAXF)
        return -1;
    const int C = K + F + 2;
    for (int64_t i = 0; i < aif_packed_size(K, F); i++)
        out[i] = 0.0f;
    out[0] = -0.5f / s2;
    out[1] = 1.0f / s2;
    for (int i = 0; i < SIDE; i++) {
        out[16 + i] = gu[i];
        out[48 + i] = gv[i];
        out[80 + i] = xm[i];
        out[112 + i] = ym[i];
    }
    float *o1 = out + HEAD, *ob1 = o1 + C * D, *o2f = ob1 + D, *ob2 = o2f + D * D, *o2b = ob2 + D;
    float *o3 = o2b + D * D, *ob3 = o3 + 3 * D, *o3t = ob3 + 3, *o1t = o3t + 3 * D;
    for (int c = 0; c < D; c++) {
        for (int ch = 0; ch < C; ch++)
            o1[ch * D + c] = w1[c * C + ch];
        ob1[c] = b1[c];
        ob2[c] = b2[c];
    }
    for (int c0 = 0; c0 < D; c0 += G) {
        const int g = D - c0 < G ? D - c0 : G;
        for (int i = 0; i < D; i++)
            for (int r = 0; r < g; r++) {
                o2f[c0 * D + i * g + r] = w2[(c0 + r) * D + i];
                o2b[c0 * D + i * g + r] = w2[i * D + c0 + r];
            }
    }
    for (int k = 0; k < 3 * D; k++)
        o3[k] = w3[k];
    for (int c = 0; c < D; c++) {
        for (int o = 0; o < 3; o++)
            o3t[c * 3 + o] = w3[o * D + c];
        for (int ch = 0; ch < K + F; ch++)
            o1t[c * (K + F) + ch] = w1[c * C + ch];
    }
    for (int k = 0; k < 3; k++)
        ob3[k] = b3[k];
    return 0;
}

/* acc[r][q] += sum_i m[i ws + r] x[i][v + q] for r < g, q < t: one register tile, the sum over i in order.
 * g <= TG, t <= TT and ws are constants where it is inlined, so the accumulators live in registers. The loop
 * over i stays a loop: unrolled, GCC hoists the weights' broadcasts and folds every x load into its FMA, and
 * the tile then waits on the load ports (68 % of the FMA peak for the whole kernel against 90 % rolled, AVX2 on
 * Zen 4; 45 % against 89 % with AVX-512). */
static inline __attribute__((always_inline)) void tile(const int g, const int t, const float *m, const int ws,
                                                       const vec x[D][V], const int v, vec acc[TG][TT])
{
#pragma GCC unroll 1
    for (int i = 0; i < D; i++)
#pragma GCC unroll 8
        for (int r = 0; r < g; r++) {
            const float w = m[i * ws + r];
#pragma GCC unroll 4
            for (int q = 0; q < t; q++)
                acc[r][q] += w * x[i][v + q];
        }
}

enum { LINEAR, RELU, GATED }; /* what a dense layer does to its sums: nothing, a ReLU, the mask where gate > 0 */

/* out[c0 + r] = bias[c0 + r] (0 without one) + sum_i m[i ws + r] x[i] for the g outputs from c0, tiles of t
 * vectors (`tile`), then `how` (gate: the pre-ReLU layer whose mask a backward pass applies, GATED only) */
static inline __attribute__((always_inline)) void dense(const int g, const int t, const float *m, const int ws,
                                                        const vec x[D][V], const float *bias, const int how,
                                                        const vec gate[D][V], const int c0, vec out[][V])
{
    const vec zero = {0};
    for (int v = 0; v < V; v += t) {
        vec acc[TG][TT];
        for (int r = 0; r < g; r++)
            for (int q = 0; q < t; q++)
                acc[r][q] = bias ? zero + bias[c0 + r] : zero;
        tile(g, t, m, ws, x, v, acc);
        for (int r = 0; r < g; r++)
            for (int q = 0; q < t; q++) {
                const vec a = acc[r][q];
                out[c0 + r][v + q] = how == RELU    ? keep(a, ~(a <= zero)) /* NaN stays, as in torch */
                                     : how == GATED ? keep(a, ~(gate[c0 + r][v + q] <= zero))
                                                    : a;
            }
    }
}

/* One batch row: z [2K + F], img and pred [3][SIDE][SIDE], g [2K + F]. K and F are compile-time constants in
 * the specialised copies below and run-time values in the generic one. */
static inline __attribute__((always_inline)) void row(const struct net *n, const int K, const int F, const float *z,
                                                      const float *img, float *pred, float *g)
{
    const int C = K + F + 2;
    const vec zero = {0};
    const vec tiny = zero + FLT_MIN;
    const float *wx = n->w1 + (C - 2) * D, *wy = n->w1 + (C - 1) * D;
    float ex[MAXK][SIDE], ey[MAXK][SIDE], du[MAXK][SIDE], dv[MAXK][SIDE], base[D];
    for (int k = 0; k < K; k++)
        for (int i = 0; i < SIDE; i++) {
            du[k][i] = n->gu[i] - z[2 * k];
            dv[k][i] = n->gv[i] - z[2 * k + 1];
            ex[k][i] = expf(n->c * du[k][i] * du[k][i]);
            ey[k][i] = expf(n->c * dv[k][i] * dv[k][i]);
        }
    for (int c = 0; c < D; c++) {
        float t = n->b1[c];
        for (int f = 0; f < F; f++)
            t += n->w1[(K + f) * D + c] * z[2 * K + f];
        base[c] = t;
    }
    vec xm[V], su[MAXK][V], sv[MAXK][V], sf[MAXF][V]; /* the x map; the row's sums for g */
    for (int v = 0; v < V; v++) {
        xm[v] = load(n->xm + W * v);
        for (int k = 0; k < K; k++)
            su[k][v] = sv[k][v] = zero;
        for (int f = 0; f < F; f++)
            sf[f][v] = zero;
    }

    for (int j = 0; j < SIDE; j++) {
        vec heat[MAXK][V], h1[D][V], h2[D][V], gh2[D][V], ga[D][V], gin[MAXK + MAXF][V], out[3][V];
        for (int k = 0; k < K; k++)
            for (int v = 0; v < V; v++) {
                vec h = load(ex[k] + W * v) * ey[k][j];
                heat[k][v] = keep(h, ~(h < tiny)); /* no subnormal operands downstream; NaN stays */
            }

        /* first layer: the heatmaps + the block's constant (bias, free latents, y map) + the x map */
        for (int c = 0; c < D; c++) {
            float t = base[c] + wy[c] * n->ym[j];
            for (int v = 0; v < V; v++) {
                vec a = t + wx[c] * xm[v];
                for (int k = 0; k < K; k++)
                    a += n->w1[k * D + c] * heat[k][v];
                h1[c][v] = keep(a, ~(a <= zero)); /* ReLU, NaN stays (as in torch) */
            }
        }

        /* second layer and its ReLU, G channels at a time */
        for (int c0 = 0; c0 + G <= D; c0 += G)
            dense(G, T, n->p2f + c0 * D, G, h1, n->b2, RELU, 0, c0, h2);
        if (D % G)
            dense(D % G, REM_T, n->p2f + (D - D % G) * D, D % G, h1, n->b2, RELU, 0, D - D % G, h2);

        /* the output layer, then the prediction error e = image - P */
        dense(3, OUT_T, n->w3t, 3, h2, n->b3, LINEAR, 0, 0, out);
        for (int o = 0; o < 3; o++)
            for (int v = 0; v < V; v++) {
                const int at = o * PIX + j * SIDE + W * v;
                store(pred + at, out[o][v]);
                out[o][v] = load(img + at) - out[o][v];
            }

        /* back through the output layer and the second ReLU */
        for (int c = 0; c < D; c++)
            for (int v = 0; v < V; v++) {
                vec s = n->w3[c] * out[0][v];
                s += n->w3[D + c] * out[1][v];
                s += n->w3[2 * D + c] * out[2][v];
                gh2[c][v] = keep(s, ~(h2[c][v] <= zero)); /* as torch: a NaN passes */
            }

        /* back through the second layer and the first ReLU */
        for (int c0 = 0; c0 + G <= D; c0 += G)
            dense(G, T, n->p2b + c0 * D, G, gh2, 0, GATED, h1, c0, ga);
        if (D % G)
            dense(D % G, REM_T, n->p2b + (D - D % G) * D, D % G, gh2, 0, GATED, h1, D - D % G, ga);

        /* into the input channels that depend on z, 4 at a time */
        for (int ch0 = 0; ch0 + 4 <= K + F; ch0 += 4)
            dense(4, IN_T, n->w1t + ch0, K + F, ga, 0, LINEAR, 0, ch0, gin);
        if ((K + F) % 4)
            dense((K + F) % 4, IN_T, n->w1t + K + F - (K + F) % 4, K + F, ga, 0, LINEAR, 0, K + F - (K + F) % 4, gin);

        /* d heat_k / d u_k = heat_k (gu - u_k) / s^2, likewise for v_k; a free latent's g is its channel's sum */
        for (int v = 0; v < V; v++) {
            for (int k = 0; k < K; k++) {
                vec q = gin[k][v] * heat[k][v];
                su[k][v] += q * load(du[k] + W * v);
                sv[k][v] += q * dv[k][j];
            }
            for (int f = 0; f < F; f++)
                sf[f][v] += gin[K + f][v];
        }
    }

    for (int k = 0; k < K; k++) {
        g[2 * k] = total(su[k]) * n->s2inv;
        g[2 * k + 1] = total(sv[k]) * n->s2inv;
    }
    for (int f = 0; f < F; f++)
        g[2 * K + f] = total(sf[f]);
}

#define SPECIAL(k, f)                                                                                         \
    static void row_##k##_##f(const struct net *n, const float *z, const float *img, float *pred, float *g)  \
    {                                                                                                         \
        row(n, k, f, z, img, pred, g);                                                                        \
    }
SPECIAL(2, 2)
SPECIAL(3, 2)
SPECIAL(4, 2)

static void row_any(const struct net *n, const float *z, const float *img, float *pred, float *g)
{
    row(n, n->K, n->F, z, img, pred, g);
}

/* The batch: z [B][2K + F], img and pred [B][3][SIDE][SIDE], g [B][2K + F], float32, C-contiguous; w from
 * aif_pack with the same K and F. Returns 0, or -1 when K or F is out of range. */
int aif_vjp(int64_t B, int K, int F, const float *w, const float *z, const float *img, float *pred, float *g)
{
    if (K < 1 || K > MAXK || F < 0 || F > MAXF)
        return -1;
    const struct net n = view(w, K, F);
    void (*fn)(const struct net *, const float *, const float *, float *, float *) = row_any;
    if (F == 2 && K >= 2 && K <= 4)
        fn = K == 2 ? row_2_2 : K == 3 ? row_3_2 : row_4_2;
    const int L = 2 * K + F;
    for (int64_t b = 0; b < B; b++)
        fn(&n, z + b * L, img + b * 3 * PIX, pred + b * 3 * PIX, g + b * L);
    return 0;
}

/* The floating-point peak of one core at this build's vector width, for the bench (aifpaper.bench): `iterations`
 * rounds of CHAINS independent accumulators, each one vector fused multiply-add per round (a * x + b, which
 * -ffp-contract=fast makes one instruction where the ISA has FMA). CHAINS chains cover two FMA ports of 4 to 5
 * cycles' latency; 12 of them, the multiplier and the addend fit the 16 registers of AVX2. Each accumulator
 * converges to b / (1 - a) = 1, so no value becomes subnormal or infinite. Returns the sum of every lane, so the
 * compiler cannot drop the loop; aif_fma_flops gives its FLOPs per round. */
#define CHAINS 12

int aif_fma_flops(void) { return 2 * CHAINS * LANES; } /* FLOPs per round: a multiply-add is 2 per lane */

float aif_fma_peak(int64_t iterations)
{
    const vec zero = {0};
    const vec a = zero + 0.999f, b = zero + 1e-3f;
    vec acc[CHAINS];
    for (int c = 0; c < CHAINS; c++)
        acc[c] = zero + (float)(c + 2); /* none at the fixed point 1, which the compiler would fold */
    for (int64_t n = 0; n < iterations; n++) {
#pragma GCC unroll 12
        for (int c = 0; c < CHAINS; c++)
            acc[c] = acc[c] * a + b;
    }
    float t = 0.0f;
    for (int c = 0; c < CHAINS; c++)
        for (int l = 0; l < W; l++)
            t += acc[c][l];
    return t;
}
