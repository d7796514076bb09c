/* The time of one hmas_controller_step on this machine: the cost an ECU pays per tick, and
   with road preview the cost of its ring (8 products per stored road sample). Not a test:
   docs/export.md gives the command and the numbers. Build it against an exported controller:

     hmas export RUN --controller --sample-rate 5000 --format c --out DIR
     cc -O2 -std=c99 -D_POSIX_C_SOURCE=199309L -ffp-contract=off -I DIR \
        tests/c/step_time.c DIR/hmas_controller.c -o step_time && ./step_time

   The controller is unstable on its own, so the state is reset every 20 ticks (an open-loop
   run would overflow to inf and time something else). */
#include <stdio.h>
#include <time.h>
#include "hmas_controller.h"

int main(void)
{
    hmas_controller_state s;
    double y[HMAS_CONTROLLER_N_Y], u[HMAS_CONTROLLER_N_U];
#ifdef HMAS_CONTROLLER_N_R
    double r[HMAS_CONTROLLER_N_R] = {1e-3, -2e-3};
#endif
    const long n = 2000000;
    long k;
    int i;
    double sum = 0.0;
    struct timespec a, b;
    hmas_controller_init(&s);
    clock_gettime(CLOCK_MONOTONIC, &a);
    for (k = 0; k < n; k++) {
        for (i = 0; i < HMAS_CONTROLLER_N_Y; i++) {
            y[i] = 1e-3 * (double)((k + i) % 7) - 3e-3;
        }
#ifdef HMAS_CONTROLLER_N_R
        hmas_controller_step(&s, y, r, u);
#else
        hmas_controller_step(&s, y, u);
#endif
        sum += u[0];
        if (k % 20 == 0) {
            hmas_controller_init(&s);
        }
    }
    clock_gettime(CLOCK_MONOTONIC, &b);
    printf("%.3f us per step (checksum %g)\n",
           ((double)(b.tv_sec - a.tv_sec) * 1e9 + (double)(b.tv_nsec - a.tv_nsec)) / (double)n / 1e3,
           sum);
    return 0;
}
