/* The worlds' physics (aifpaper.worlds: _aimed, _moved, _clocked with _ticked) in C for the CPU, every output
the numpy code's bit for bit: the same IEEE float64 operations on the same values in the same order (built with
-ffp-contract=off, without -ffast-math), and the controller's norm by the same square root as camera.root
(torch's, which is MKL's vdSqrt: its address is handed over once, aif_worlds_sqrt). Worlds are independent:
world b's outputs are a function of its own row only. Masks are bool bytes. */

#include <stdint.h>

typedef void (*vd_sqrt)(int n, const double *x, double *y);
static vd_sqrt mkl_sqrt;

void aif_worlds_sqrt(void *fn) { mkl_sqrt = (vd_sqrt)fn; }

static double norm(double a, double b) {  // worlds._norm: the root of a^2 + b^2
    double x = a * a + b * b, r;
    mkl_sqrt(1, &x, &r);
    return r;
}

static double maximum(double x, double y) { return (x != x || x >= y) ? x : y; }  // np.maximum: NaN wins
static double minimum(double x, double y) { return (x != x || x <= y) ? x : y; }  // np.minimum: NaN wins

/* World.command for the worlds in m: c (B, 2) commands, lo and hi (B,) limits, pitch and yaw (B,); target
   and direction (B, 2) and moving (B,) in, the new ones out. */
int aif_aimed(int64_t B, const double *c, const double *lo, const double *hi, const double *pitch,
              const double *yaw, const uint8_t *m, const double *target, const double *direction,
              const uint8_t *moving, double *target_out, double *direction_out, uint8_t *moving_out) {
    if (!mkl_sqrt) return -1;
    for (int64_t b = 0; b < B; b++) {
        const double *cb = c + 2 * b;
        double aim[2], d[2];
        if (!m[b]) {
            for (int i = 0; i < 2; i++)
                target_out[2 * b + i] = target[2 * b + i], direction_out[2 * b + i] = direction[2 * b + i];
            moving_out[b] = moving[b];
            continue;
        }
        for (int i = 0; i < 2; i++) aim[i] = minimum(maximum(cb[i], lo[b]), hi[b]);
        d[0] = aim[0] - pitch[b], d[1] = aim[1] - yaw[b];
        double n = norm(d[0], d[1]);
        for (int i = 0; i < 2; i++) {
            target_out[2 * b + i] = aim[i];
            direction_out[2 * b + i] = n > 0 ? d[i] / n : 0.0;
        }
        moving_out[b] = 1;
    }
    return 0;
}

/* World._move_balls for the worlds in m: pos (B, K, 3), vel (B, K, 2) (y, z), dt (B,), lo and hi (B, K, 2)
   turning points, moves (B, K). */
int aif_moved(int64_t B, int K, const uint8_t *m, const double *pos, const double *vel, const double *dt,
              const double *lo, const double *hi, const uint8_t *moves, double *pos_out, double *vel_out) {
    for (int64_t b = 0; b < B; b++)
        for (int k = 0; k < K; k++) {
            const double *p = pos + (b * K + k) * 3, *v = vel + (b * K + k) * 2;
            const double *l = lo + (b * K + k) * 2, *h = hi + (b * K + k) * 2;
            double *po = pos_out + (b * K + k) * 3, *vo = vel_out + (b * K + k) * 2;
            int go = m[b] && moves[b * K + k];
            po[0] = p[0];
            for (int i = 0; i < 2; i++) {
                double x = p[1 + i] + v[i] * dt[b];
                int over = x > h[i], under = x < l[i], flip = (over || under) && go;
                if (flip) x = 2 * (over ? h[i] : l[i]) - x;
                po[1 + i] = go ? x : p[1 + i];
                vo[i] = flip ? -v[i] : v[i];
            }
        }
    return 0;
}

/* World.step's clocks for the worlds in m, with up to `ticks` controller ticks each (_ticked) and the sensor
   refresh: clock, t, steps (int64), pitch, yaw, moving out, and refresh = m and steps % period == 0. */
int aif_clocked(int64_t B, int ticks, const uint8_t *m, const double *clock, const double *t, const int64_t *steps,
                const double *dt, const double *due_at, const double *cdt, const int64_t *period,
                const uint8_t *moving, const double *target, const double *direction, const double *pitch,
                const double *yaw, const double *turn, const double *snap_deg, double *clock_out, double *t_out,
                int64_t *steps_out, double *pitch_out, double *yaw_out, uint8_t *moving_out, uint8_t *refresh) {
    if (!mkl_sqrt) return -1;
    for (int64_t b = 0; b < B; b++) {
        double c = m[b] ? clock[b] + dt[b] : clock[b], p = pitch[b], y = yaw[b];
        int mov = moving[b];
        for (int i = 0; i < ticks && m[b] && c >= due_at[b]; i++) {
            if (mov) {
                double tp = target[2 * b], ty = target[2 * b + 1];
                if (norm(tp - p, ty - y) > snap_deg[b])
                    p = p + turn[b] * direction[2 * b], y = y + turn[b] * direction[2 * b + 1];
                else
                    p = tp, y = ty, mov = 0;  // the snap onto the target
            }
            c = c - cdt[b];
        }
        int64_t s = steps[b] + m[b];
        clock_out[b] = c, t_out[b] = m[b] ? t[b] + dt[b] : t[b], steps_out[b] = s;
        pitch_out[b] = p, yaw_out[b] = y, moving_out[b] = mov;
        refresh[b] = m[b] && s % period[b] == 0;
    }
    return 0;
}
