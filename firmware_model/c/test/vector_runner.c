/**
 * @file vector_runner.c
 * @brief Replays the golden vectors (vectors/NAME.txt) against the C twin; every output must be equal.
 *
 * Usage: vector_runner FILE...
 *
 * The format is documented in tools/export_vectors.py: a header line
 * "TLFMVEC <version> <name> <records>", '#' comments, and one record per
 * line, a tag and whitespace-separated decimal integers. No parser library:
 * fgets, strtok and strtoll. Prints the records checked per file and tag and
 * the first mismatches; exits 1 on any mismatch or malformed line, 2 on a
 * usage or I/O error.
 *
 * Built with -DVECTOR_RUNNER_INSN (on Arm, `make insn-cm0` ... `insn-cm33`) it also times
 * fw_node_tick before each T record and fw_node_on_frame on each R record's frame, on
 * copies of the state (test/insn_measure.c), and prints one `I` line per figure.
 */
#include <errno.h>
#include <inttypes.h>
#include <stdbool.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "../fw.h"
#include "../fw_node.h"
#include "../q15.h"
#include "../smc_gains_paper.h"
#include "../smc_q15.h"
#ifdef VECTOR_RUNNER_INSN
#include "insn_measure.h"
#endif

#define FORMAT_VERSION 1L
#define MAX_TOKENS 64
#define MAX_LINE 2048
#define MAX_REPORTED 10
#define N_TAGS 9

static const char TAGS[N_TAGS] = {'P', 'G', 'H', 'L', 'S', 'E', 'W', 'R', 'T'};

typedef struct {
    const char *path;
    long line;
    long records;
    long by_tag[N_TAGS];
    long mismatches;
    long errors;
    smc_q15_t smc;
    bool have_smc;
    fw_t fw;
    bool have_fw;
} run_t;

static long g_reported;

static int tag_index(char tag)
{
    int i;
    for (i = 0; i < N_TAGS; i++) {
        if (TAGS[i] == tag) {
            return i;
        }
    }
    return -1;
}

static void fail(run_t *r, const char *what, long long expected, long long got)
{
    r->mismatches++;
    if (g_reported < MAX_REPORTED) {
        fprintf(stderr, "%s:%ld: %s: expected %lld, got %lld\n", r->path, r->line, what, expected,
                got);
    }
    g_reported++;
}

static void error(run_t *r, const char *what)
{
    r->errors++;
    fprintf(stderr, "%s:%ld: malformed record: %s\n", r->path, r->line, what);
}

#define CHECK(r, what, expected, got) \
    do { \
        if ((long long)(expected) != (long long)(got)) { \
            fail((r), (what), (long long)(expected), (long long)(got)); \
        } \
    } while (0)

/* One output of the twin, named as a mismatch reports it. */
typedef struct {
    const char *what;
    long long got;
} output_t;

/* A record's expected values, in order, against the twin's outputs in the same order. */
static void check_outputs(run_t *r, const long long *expected, const output_t *out, int n)
{
    int i;
    for (i = 0; i < n; i++) {
        CHECK(r, out[i].what, expected[i], out[i].got);
    }
}

/* Parse tokens[0..n) as decimal integers into v; false on any non-number. */
static bool parse_ints(char **tok, int n, long long *v)
{
    int i;
    for (i = 0; i < n; i++) {
        char *end;
        errno = 0;
        v[i] = strtoll(tok[i], &end, 10);
        if (errno != 0 || end == tok[i] || *end != '\0') {
            return false;
        }
    }
    return true;
}

static void read_link(const long long *v, smc_link_q15_t *c)
{
    c->thd_fract = (q15_t)v[0];
    c->thd_rshift = (uint8_t)v[1];
    c->ph_fract = (q15_t)v[2];
    c->ph_rshift = (uint8_t)v[3];
    c->zeta_fract = (q15_t)v[4];
    c->zeta_lshift = (uint8_t)v[5];
    c->zeta_rshift = (uint8_t)v[6];
    c->k_sw = (q15_t)v[7];
    c->u_lim = (q15_t)v[8];
    c->bl_fract = (q15_t)v[9];
    c->bl_rshift = (uint8_t)v[10];
}

static bool link_equal(const smc_link_q15_t *a, const smc_link_q15_t *b)
{
    return a->thd_fract == b->thd_fract && a->thd_rshift == b->thd_rshift &&
           a->ph_fract == b->ph_fract && a->ph_rshift == b->ph_rshift &&
           a->zeta_fract == b->zeta_fract && a->zeta_lshift == b->zeta_lshift &&
           a->zeta_rshift == b->zeta_rshift && a->k_sw == b->k_sw && a->u_lim == b->u_lim &&
           a->bl_fract == b->bl_fract && a->bl_rshift == b->bl_rshift;
}

static void rec_prim(run_t *r, char **tok, int n)
{
    long long v[4];
    const char *op = tok[0];
    long long got;
    int nargs;

    if (n < 3 || n > 5 || !parse_ints(tok + 1, n - 1, v)) {
        error(r, "P op args... expected");
        return;
    }
    nargs = n - 2;
    if (strcmp(op, "ssat") == 0 && nargs == 2) {
        got = ssat((q31_t)v[0], (uint32_t)v[1]);
    } else if (strcmp(op, "clip") == 0 && nargs == 3) {
        got = clip((q31_t)v[0], (q31_t)v[1], (q31_t)v[2]);
    } else if (strcmp(op, "clip_q63") == 0 && nargs == 3) {
        got = clip_q63((q63_t)v[0], (q63_t)v[1], (q63_t)v[2]);
    } else if (strcmp(op, "add_q15") == 0 && nargs == 2) {
        got = add_q15((q15_t)v[0], (q15_t)v[1]);
    } else if (strcmp(op, "sub_q15") == 0 && nargs == 2) {
        got = sub_q15((q15_t)v[0], (q15_t)v[1]);
    } else if (strcmp(op, "mult_q15") == 0 && nargs == 2) {
        got = mult_q15((q15_t)v[0], (q15_t)v[1]);
    } else if (strcmp(op, "scale_q15") == 0 && nargs == 3) {
        got = scale_q15((q15_t)v[0], (q15_t)v[1], (int32_t)v[2]);
    } else if (strcmp(op, "shift_q15") == 0 && nargs == 2) {
        got = shift_q15((q15_t)v[0], (int32_t)v[1]);
    } else if (strcmp(op, "negate_q15") == 0 && nargs == 1) {
        got = negate_q15((q15_t)v[0]);
    } else if (strcmp(op, "abs_q15") == 0 && nargs == 1) {
        got = abs_q15((q15_t)v[0]);
    } else if (strcmp(op, "sign") == 0 && nargs == 1) {
        got = sign((q63_t)v[0]);
    } else {
        error(r, "unknown primitive or wrong argument count");
        return;
    }
    CHECK(r, op, v[nargs], got);
}

static void rec_gains(run_t *r, const long long *v)
{
    r->smc.boundary = v[0] != 0;
    r->smc.ticks = (uint32_t)v[1];
    r->smc.sat_count = (uint16_t)v[2];
    read_link(v + 3, &r->smc.link1);
    read_link(v + 14, &r->smc.link2);
    r->have_smc = true;
}

static void rec_header_gains(run_t *r)
{
    static const smc_q15_t paper = SMC_GAINS_PAPER;
    if (!r->have_smc) {
        error(r, "H before G");
        return;
    }
    CHECK(r, "SMC_GAINS_PAPER.link1", 1, link_equal(&paper.link1, &r->smc.link1));
    CHECK(r, "SMC_GAINS_PAPER.link2", 1, link_equal(&paper.link2, &r->smc.link2));
    CHECK(r, "SMC_GAINS_PAPER.boundary", r->smc.boundary, paper.boundary);
}

static void rec_law(run_t *r, const long long *v)
{
    smc_law_out_q15_t o;
    if (v[0] != 1 && v[0] != 2) {
        error(r, "L: link is 1 or 2");
        return;
    }
    smc_law_q15(v[0] == 1 ? &r->smc.link1 : &r->smc.link2, r->smc.boundary, (q15_t)v[1],
                (q15_t)v[2], (q15_t)v[3], &o);
    {
        const output_t out[9] = {
            {"law u", o.u},         {"law sgn_s", o.sgn_s}, {"law s_zeta", o.s_zeta},
            {"law s_acc", o.s_acc}, {"law sw", o.sw},       {"law k_term", o.k_term},
            {"law t_thd", o.t_thd}, {"law t_ph", o.t_ph},   {"law acc", o.acc},
        };
        check_outputs(r, v + 4, out, 9);
    }
}

static void rec_step(run_t *r, const long long *v)
{
    smc_out_q15_t o;
    smc_step_q15(&r->smc, (q15_t)v[0], (q15_t)v[1], (q15_t)v[2], (q15_t)v[3], (q15_t)v[4],
                 (q15_t)v[5], &o);
    {
        const output_t out[6] = {
            {"step u1", o.u1},     {"step u2", o.u2},     {"step sat1", o.sat1},
            {"step sat2", o.sat2}, {"step sgn1", o.sgn1}, {"step sgn2", o.sgn2},
        };
        check_outputs(r, v + 6, out, 6);
    }
}

static void rec_state(run_t *r, const long long *v)
{
    CHECK(r, "smc ticks", v[0], r->smc.ticks);
    CHECK(r, "smc sat_count", v[1], r->smc.sat_count);
}

static void rec_firmware(run_t *r, const long long *v)
{
    fw_config_t cfg;
    cfg.watchdog_ticks = (uint8_t)v[0];
    cfg.latch = v[1] != 0;
    cfg.clear_ticks = (uint16_t)v[2];
    cfg.xcp_max_dto = XCP_MAX_DTO_DEFAULT;
    CHECK(r, "fw_init", 0, fw_init(&r->fw, &cfg, &r->smc));
    r->have_fw = true;
}

/* The records of a fixed length: their integers, whether a G must come first, their usage. */
typedef struct {
    char tag;
    int count;
    bool after_g;
    const char *usage;
    void (*apply)(run_t *r, const long long *v);
} fixed_record_t;

static const fixed_record_t FIXED_RECORDS[] = {
    {'G', 25, false, "G boundary ticks sat_count link1[11] link2[11]", rec_gains},
    {'L', 13, true, "L link th thd ph u sgn_s s_zeta s_acc sw k_term t_thd t_ph acc (after G)",
     rec_law},
    {'S', 12, true, "S th1 thd1 ph1 th2 thd2 ph2 u1 u2 sat1 sat2 sgn1 sgn2 (after G)", rec_step},
    {'E', 2, true, "E ticks sat_count (after G)", rec_state},
    {'W', 3, true, "W watchdog_ticks latch clear_ticks (after G)", rec_firmware},
};

/* A record of a fixed length: its integers checked against its entry, then applied. */
static void rec_fixed(run_t *r, char tag, char **tok, int n)
{
    long long v[MAX_TOKENS];
    size_t i;
    for (i = 0; i < sizeof FIXED_RECORDS / sizeof FIXED_RECORDS[0]; i++) {
        const fixed_record_t *f = &FIXED_RECORDS[i];
        if (f->tag != tag) {
            continue;
        }
        if (n != f->count || !parse_ints(tok, n, v) || (f->after_g && !r->have_smc)) {
            error(r, f->usage);
        } else {
            f->apply(r, v);
        }
        return;
    }
}

static void rec_rx(run_t *r, char **tok, int n)
{
    long long v[16];
    uint8_t data[8];
    long long len;
    int i;
    if (n < 6 || n > 14 || !parse_ints(tok, n, v) || !r->have_fw) {
        error(r, "R can_id is_extended is_remote is_error len data[len] result (after W)");
        return;
    }
    len = v[4];
    if (len < 0 || len > 8 || n != 6 + len) {
        error(r, "R: len does not match the data bytes");
        return;
    }
    for (i = 0; i < len; i++) {
        data[i] = (uint8_t)v[5 + i];
    }
#ifdef VECTOR_RUNNER_INSN
    insn_measure_frame(&r->fw, (uint32_t)v[0], v[1] != 0, v[2] != 0, v[3] != 0, data,
                       (uint8_t)len, r->path, r->line);
#endif
    CHECK(r, "fw_rx result", v[5 + len],
          fw_rx(&r->fw, (uint32_t)v[0], v[1] != 0, v[2] != 0, v[3] != 0, data, (uint8_t)len));
}

static void rec_tick(run_t *r, char **tok, int n)
{
    long long v[MAX_TOKENS];
    fw_out_t o;
    fw_status_t st;
    fw_frame_t frames[FW_NODE_MAX_FRAMES];
    uint32_t nframes;
    uint32_t k;
    int i;
    if (n < 17 || !parse_ints(tok, n, v) || !r->have_fw || v[16] < 1 ||
        v[16] > (long long)FW_NODE_MAX_FRAMES || n != 17 + 10 * v[16]) {
        error(r, "T outputs[5] status[6] internal[5] nframes (id len data[8])* (after W)");
        return;
    }
#ifdef VECTOR_RUNNER_INSN
    insn_measure_tick(&r->fw, r->path, r->line);
#endif
    nframes = fw_node_tick(&r->fw, &o, frames);
    fw_status(&r->fw, &st);
    {
        const output_t out[17] = {
            {"tick u1", o.u1},
            {"tick u2", o.u2},
            {"tick sat1", o.sat1},
            {"tick sat2", o.sat2},
            {"tick fault", o.fault},
            {"status state", st.state},
            {"status fault_code", st.fault_code},
            {"status rx_ok", st.rx_ok},
            {"status rx_rejected", st.rx_rejected},
            {"status ticks", st.ticks},
            {"status sat_count", st.sat_count},
            {"fw seq", r->fw.seq},
            {"fw lost_frames", r->fw.lost_frames},
            {"fw trips", r->fw.trips},
            {"fw trip_tick", r->fw.trip_tick},
            {"fw tx_counter", r->fw.tx_counter},
            {"frames", nframes},
        };
        check_outputs(r, v, out, 17);
    }
    for (k = 0u; k < nframes && (long long)k < v[16]; k++) {
        const long long *f = v + 17 + 10 * k;
        CHECK(r, "frame id", f[0], frames[k].id);
        CHECK(r, "frame len", f[1], frames[k].len);
        for (i = 0; i < 8; i++) {
            CHECK(r, "frame byte", f[2 + i], frames[k].data[i]);
        }
    }
}

static int run_file(const char *path, long *total_records, long *total_bad)
{
    char buf[MAX_LINE];
    char *tok[MAX_TOKENS];
    run_t r;
    FILE *f;
    char name[64];
    long version = 0;
    long declared = -1;
    int i;

    memset(&r, 0, sizeof r);
    r.path = path;
    f = fopen(path, "r");
    if (f == NULL) {
        fprintf(stderr, "%s: %s\n", path, strerror(errno));
        return 2;
    }
    if (fgets(buf, sizeof buf, f) == NULL ||
        sscanf(buf, "TLFMVEC %ld %63s %ld", &version, name, &declared) != 3 ||
        version != FORMAT_VERSION) {
        fprintf(stderr, "%s:1: not a TLFMVEC %ld file\n", path, FORMAT_VERSION);
        fclose(f);
        return 2;
    }
    r.line = 1;
    while (fgets(buf, sizeof buf, f) != NULL) {
        int n = 0;
        int t;
        char *p;
        r.line++;
        if (strchr(buf, '\n') == NULL && !feof(f)) {
            error(&r, "line too long");
            break;
        }
        if (buf[0] == '#' || buf[0] == '\n') {
            continue;
        }
        for (p = strtok(buf, " \t\r\n"); p != NULL && n < MAX_TOKENS; p = strtok(NULL, " \t\r\n")) {
            tok[n++] = p;
        }
        if (n == 0) {
            continue;
        }
        t = tag_index(tok[0][0]);
        if (t < 0 || tok[0][1] != '\0') {
            error(&r, "unknown tag");
            continue;
        }
        r.records++;
        r.by_tag[t]++;
        switch (tok[0][0]) {
        case 'P': rec_prim(&r, tok + 1, n - 1); break;
        case 'H': rec_header_gains(&r); break;
        case 'R': rec_rx(&r, tok + 1, n - 1); break;
        case 'T': rec_tick(&r, tok + 1, n - 1); break;
        default: rec_fixed(&r, tok[0][0], tok + 1, n - 1); break;
        }
    }
    fclose(f);
    if (r.records != declared) {
        fprintf(stderr, "%s: header declares %ld records, file has %ld\n", path, declared,
                r.records);
        r.errors++;
    }
    printf("%-28s %6ld records:", name, r.records);
    for (i = 0; i < N_TAGS; i++) {
        if (r.by_tag[i] != 0) {
            printf(" %c %ld", TAGS[i], r.by_tag[i]);
        }
    }
    printf("; %ld mismatches%s\n", r.mismatches, r.errors ? ", MALFORMED" : "");
    *total_records += r.records;
    *total_bad += r.mismatches + r.errors;
    return 0;
}

int main(int argc, char **argv)
{
    long total = 0;
    long bad = 0;
    int i;

    if (argc < 2) {
        fprintf(stderr, "usage: %s VECTOR_FILE...\n", argv[0]);
        return 2;
    }
#ifdef VECTOR_RUNNER_INSN
    insn_measure_start();
#endif
    for (i = 1; i < argc; i++) {
        if (run_file(argv[i], &total, &bad) != 0) {
            return 2;
        }
    }
    printf("total: %ld records in %d files, %ld mismatches: %s\n", total, argc - 1, bad,
           bad == 0 ? "PASS (bit-exact)" : "FAIL");
    return bad == 0 ? 0 : 1;
}
