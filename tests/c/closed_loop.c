/* A test bench for hmas's generated C: the controller (hmas_controller.c) closed with the
   vehicle (hmas_vehicle.c) as the car closes them (SPEC section 17 timing), on a road record of
   hmas simulate. Prints, per tick, the command and every vehicle output (%.17e, exact), which
   the test compares bit for bit with hmas's own run of the same loop (sampled.csv).

   A controller with road preview (HMAS_CONTROLLER_N_R defined) reads the road heights ahead
   from the record's columns road_ahead_1, road_ahead_2 at each tick, sampled with y.

   usage: closed_loop ROAD.csv I_1 .. I_p   (I_j: the vehicle output that is sensor j) */
#include <stdio.h>
#include <stdlib.h>
#include "hmas_controller.h"
#include "hmas_vehicle.h"

static hmas_controller_state ctrl;
static hmas_vehicle_state car;

int main(int argc, char **argv)
{
    char line[1024];
    int map[HMAS_CONTROLLER_N_Y];
    double u[HMAS_CONTROLLER_N_U], w[HMAS_VEHICLE_N_W], o[HMAS_VEHICLE_N_OUT];
    double y[HMAS_CONTROLLER_N_Y], t, q[4];
#ifdef HMAS_CONTROLLER_N_R
    double r[HMAS_CONTROLLER_N_R];
#endif
    int i, ticks = 0;
    FILE *f;
    if (argc != 2 + HMAS_CONTROLLER_N_Y) {
        fprintf(stderr, "usage: %s ROAD.csv and %d sensor indices\n", argv[0],
                HMAS_CONTROLLER_N_Y);
        return 2;
    }
    for (i = 0; i < HMAS_CONTROLLER_N_Y; i++) {
        map[i] = atoi(argv[2 + i]);
        if (map[i] < 0 || map[i] >= HMAS_VEHICLE_N_OUT) {
            fprintf(stderr, "sensor index %d out of range\n", map[i]);
            return 2;
        }
    }
    f = fopen(argv[1], "r");
    if (f == NULL || fgets(line, sizeof line, f) == NULL) {
        fprintf(stderr, "cannot read %s\n", argv[1]);
        return 2;
    }
    hmas_controller_init(&ctrl);
    hmas_vehicle_init(&car);
    while (fgets(line, sizeof line, f) != NULL) {
#ifdef HMAS_CONTROLLER_N_R
        if (sscanf(line, "%lf,%lf,%lf,%lf,%lf,%lf,%lf", &t, &q[0], &q[1], &q[2], &q[3], &r[0],
                   &r[1]) != 7) {
#else
        if (sscanf(line, "%lf,%lf,%lf,%lf,%lf", &t, &q[0], &q[1], &q[2], &q[3]) != 5) {
#endif
            fprintf(stderr, "bad road line %d\n", ticks + 2);
            return 2;
        }
        for (i = 0; i < 4; i++) {
            w[i] = ctrl.u[i]; /* the command held over this tick */
            w[4 + i] = q[i];
        }
        hmas_vehicle_outputs(&car, w, o);
        printf("%.17e", t);
        for (i = 0; i < 4; i++) {
            printf(",%.17e", w[i]);
        }
        for (i = 0; i < HMAS_VEHICLE_N_OUT; i++) {
            printf(",%.17e", o[i]);
        }
        printf("\n");
        for (i = 0; i < HMAS_CONTROLLER_N_Y; i++) {
            y[i] = o[map[i]];
        }
        if (hmas_vehicle_step(&car, w, HMAS_CONTROLLER_DT) != 0) {
            fprintf(stderr, "the vehicle refused the tick\n");
            return 2;
        }
#ifdef HMAS_CONTROLLER_N_R
        hmas_controller_step(&ctrl, y, r, u);
#else
        hmas_controller_step(&ctrl, y, u);
#endif
        ticks++;
    }
    fclose(f);
    return 0;
}
