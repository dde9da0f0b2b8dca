/**
 * @file bench_fault_lane.c
 * @brief The C fault lane's speed at the rig's load: lane steps per second.
 *
 *     bench_fault_lane N TICKS [all|drop|none]
 *
 * N instances, each a bus's two lanes (plant -> firmware, firmware -> plant) and a
 * babbler, stepped tick-major at 1 kHz (t = n * 1e-3), three frames a tick each way
 * (8 data bytes each). "all" (the default) puts them through every fault kind at once:
 * drop, corrupt, duplicate and reorder at 1 %, delay 2 ms with 0.5 ms jitter, eight 50 ms
 * outages a second apart and a 100 Hz babbler; "drop" a 1 % drop alone (one draw a
 * frame); "none" no fault (the lane's own cost). Times the loop alone inside C, on the wall (CLOCK_MONOTONIC) and in
 * CPU time (CLOCK_PROCESS_CPUTIME_ID: a shared host's other work left out), and prints one
 * JSON line: n, ticks, seconds, cpu_seconds, lane_steps_per_s (one lane, one tick, three
 * frames, per wall second), lane_steps_per_cpu_s, instance_ticks_per_s (both lanes and
 * the babbler) and a checksum of what was delivered (so the loop cannot be optimised
 * away).
 */
#define _POSIX_C_SOURCE 199309L

#include <inttypes.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "fault_lane.h"

#define FRAMES_PER_TICK 3u
#define DT 1e-3
#define OUT_CAP 64u

typedef struct {
    fault_lane_t lane[2];
    babbler_t babbler;
    fault_held_t held[2][64];
} bench_instance_t;

static void bench_spec(fault_spec_c_t *spec, const char *preset)
{
    uint32_t w;
    memset(spec, 0, sizeof(*spec));
    spec->babble_id = -1;
    if (strcmp(preset, "none") == 0) {
        return;
    }
    spec->drop = 0.01;
    if (strcmp(preset, "drop") == 0) {
        return;
    }
    spec->corrupt = 0.01;
    spec->duplicate = 0.01;
    spec->reorder = 0.01;
    spec->delay_s = 0.002;
    spec->jitter_s = 0.0005;
    spec->n_outages = FAULT_OUTAGES_MAX;
    for (w = 0u; w < FAULT_OUTAGES_MAX; w++) {
        spec->outage_start[w] = 1.0 + (double)w;
        spec->outage_end[w] = 1.05 + (double)w;
    }
    spec->babble_id = 0x100;
    spec->babble_hz = 100.0;
}

static uint64_t run(bench_instance_t *inst, size_t n, uint32_t ticks)
{
    fault_frame_t sent[FRAMES_PER_TICK];
    fault_frame_t got[OUT_CAP];
    fault_out_t out;
    uint64_t sum = 0u;
    uint32_t tick;
    size_t i;
    uint32_t f;
    memset(sent, 0, sizeof(sent));
    out.frames = got;
    out.frames_cap = OUT_CAP;
    out.injected = NULL;
    out.injected_cap = 0u;
    for (tick = 0u; tick < ticks; tick++) {
        double t = (double)tick * 1e-3;
        for (i = 0u; i < n; i++) {
            uint32_t d;
            for (d = 0u; d < 2u; d++) {
                for (f = 0u; f < FRAMES_PER_TICK; f++) {
                    sent[f].can_id = 0x101u + f + 0x10u * d;
                    sent[f].dlc = 8u;
                    memcpy(sent[f].data, &tick, sizeof(tick));
                }
                out.n_frames = 0u;
                out.n_injected = 0u;
                if (fault_lane_step(&inst[i].lane[d], t, sent, FRAMES_PER_TICK, &out) !=
                    FAULT_OK) {
                    return 0u;
                }
                if (d == 1u && babbler_step(&inst[i].babbler, t, &out) != FAULT_OK) {
                    return 0u;
                }
                for (f = 0u; f < out.n_frames; f++) {
                    sum += (uint64_t)got[f].data[0] + got[f].can_id;
                }
            }
        }
    }
    return sum;
}

int main(int argc, char **argv)
{
    fault_spec_c_t spec;
    bench_instance_t *inst;
    struct timespec t0;
    struct timespec t1;
    struct timespec c0;
    struct timespec c1;
    size_t n;
    uint32_t ticks;
    size_t i;
    uint64_t sum;
    double s;
    double cpu;
    const char *preset = (argc == 4) ? argv[3] : "all";
    if (argc < 3 || argc > 4 || atol(argv[1]) < 1 || atol(argv[2]) < 1 ||
        (strcmp(preset, "all") != 0 && strcmp(preset, "drop") != 0 &&
         strcmp(preset, "none") != 0)) {
        fprintf(stderr, "usage: bench_fault_lane N TICKS [all|drop|none] (N, TICKS >= 1)\n");
        return 2;
    }
    n = (size_t)atol(argv[1]);
    ticks = (uint32_t)atol(argv[2]);
    inst = calloc(n, sizeof(*inst));
    if (inst == NULL) {
        fprintf(stderr, "bench_fault_lane: out of memory for N = %zu\n", n);
        return 2;
    }
    bench_spec(&spec, preset);
    for (i = 0u; i < n; i++) {
        uint32_t key[2] = {(uint32_t)i, 0x5eedu};
        fault_lane_init(&inst[i].lane[0], &spec, key, 2u, inst[i].held[0], 64u);
        key[1] = 0x5eeeu;
        fault_lane_init(&inst[i].lane[1], &spec, key, 2u, inst[i].held[1], 64u);
        key[1] = 0xbabu;
        babbler_init(&inst[i].babbler, &spec, key, 2u, 0.0);
    }
    clock_gettime(CLOCK_MONOTONIC, &t0);
    clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &c0);
    sum = run(inst, n, ticks);
    clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &c1);
    clock_gettime(CLOCK_MONOTONIC, &t1);
    s = (double)(t1.tv_sec - t0.tv_sec) + 1e-9 * (double)(t1.tv_nsec - t0.tv_nsec);
    cpu = (double)(c1.tv_sec - c0.tv_sec) + 1e-9 * (double)(c1.tv_nsec - c0.tv_nsec);
    printf("{\"preset\": \"%s\", \"n\": %zu, \"ticks\": %" PRIu32 ", \"seconds\": %.6f, \"cpu_seconds\": %.6f, "
           "\"lane_steps_per_s\": %.0f, \"lane_steps_per_cpu_s\": %.0f, "
           "\"instance_ticks_per_s\": %.0f, \"checksum\": %" PRIu64 "}\n",
           preset, n, ticks, s, cpu, 2.0 * (double)n * (double)ticks / s,
           2.0 * (double)n * (double)ticks / cpu, (double)n * (double)ticks / s, sum);
    free(inst);
    return sum == 0u ? 1 : 0;
}
