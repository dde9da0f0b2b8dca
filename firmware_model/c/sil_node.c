/**
 * @file sil_node.c
 * @brief Software-in-the-loop firmware node: the C twin on a Linux SocketCAN bus.
 *
 * Usage: sil_node IFACE [--start-timeout S] [--idle S]
 *
 * The C counterpart of `python -m rig.run --role firmware --mode lockstep`
 * (rig/run.py _run_firmware_role, rig/hil/loops.py lockstep_firmware, firmware_model/fw_node.py
 * FirmwareNode): this file owns the socket and the clock; the firmware
 * (fw.c, smc_q15.c) and the node logic (fw_node.c: frame filter, torque and
 * status frames packed by the cantools-generated codec with the E2E CRC)
 * are bus-free.
 *
 * 1. Open a raw CAN socket on IFACE, print "ready" on stdout.
 * 2. Wait (at most --start-timeout s, default 30) for RigControl START;
 *    other frames are ignored meanwhile. Answer each START with one FwStatus.
 * 3. Event-driven lock-step (the lock-step protocol, docs/wire.md): feed every
 *    frame but the markers to fw_rx (our own TorqueCmd and FwStatus IDs
 *    excluded); on each end-of-tick marker (RigControl NOP, Mode LOCKSTEP) with a new Seq, run
 *    fw_tick and send the torque frame (counter = tx_counter, Tick = seq),
 *    and FwStatus every 100 ticks.
 * 4. Exit 0 on RigControl STOP (ID 0x010, byte 0 == 2) or after --idle s
 *    (default 5) without a frame; 1 if no plant showed up; 2 on a usage or
 *    socket error; 130/143 on SIGINT/SIGTERM.
 *
 * Gains: SMC_GAINS_PAPER (smc_gains_paper.h); config: FwConfig() defaults
 * (watchdog 3 ticks, latched, clear 10 ticks).
 */
#define _DEFAULT_SOURCE 1 /* struct ifreq, clock_gettime, poll with -std=c99 */

#include <errno.h>
#include <linux/can.h>
#include <linux/can/raw.h>
#include <net/if.h>
#include <poll.h>
#include <signal.h>
#include <stdbool.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/ioctl.h>
#include <sys/socket.h>
#include <time.h>
#include <unistd.h>

#include "fw.h"
#include "fw_node.h"
#include "generated/tlfm.h"
#include "rig_link.h"
#include "smc_gains_paper.h"

#define POLL_MS 50 /* as lockstep_firmware's port.recv(0.05) */
#define DEFAULT_START_TIMEOUT_S 30.0 /* rig.run: IDLE_TIMEOUT_S * 6 */
#define DEFAULT_IDLE_S 5.0           /* rig.run: IDLE_TIMEOUT_S */

static volatile sig_atomic_t g_signal;

static void on_signal(int sig)
{
    g_signal = sig;
}

static double now_s(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec + (double)ts.tv_nsec * 1e-9;
}

typedef struct {
    uint32_t id;
    bool is_extended;
    bool is_remote;
    bool is_error;
    uint8_t len;
    uint8_t data[8];
} rx_frame_t;

typedef struct {
    int fd;
    uint32_t frames_tx;
    uint32_t frames_rx;
} port_t;

static int port_open(port_t *port, const char *iface)
{
    struct ifreq ifr;
    struct sockaddr_can addr;

    port->frames_tx = 0u;
    port->frames_rx = 0u;
    if (strlen(iface) >= IFNAMSIZ) {
        (void)fprintf(stderr, "sil_node: interface name '%s' is too long\n", iface);
        return -1;
    }
    port->fd = socket(PF_CAN, SOCK_RAW, CAN_RAW);
    if (port->fd < 0) {
        (void)fprintf(stderr, "sil_node: socket(PF_CAN): %s%s\n", strerror(errno),
                      (errno == EAFNOSUPPORT) ? " (this kernel has no SocketCAN; try tools/vcan-vm)"
                                              : "");
        return -1;
    }
    (void)memset(&ifr, 0, sizeof ifr);
    (void)memcpy(ifr.ifr_name, iface, strlen(iface) + 1u);
    if (ioctl(port->fd, SIOCGIFINDEX, &ifr) < 0) {
        (void)fprintf(stderr, "sil_node: %s: %s\n", iface, strerror(errno));
        close(port->fd);
        return -1;
    }
    (void)memset(&addr, 0, sizeof addr);
    addr.can_family = AF_CAN;
    addr.can_ifindex = ifr.ifr_ifindex;
    if (bind(port->fd, (struct sockaddr *)&addr, sizeof addr) < 0) {
        (void)fprintf(stderr, "sil_node: bind %s: %s\n", iface, strerror(errno));
        close(port->fd);
        return -1;
    }
    return 0;
}

/* 1: a frame in *f; 0: timeout or signal; -1: socket error. */
static int port_recv(port_t *port, int timeout_ms, rx_frame_t *f)
{
    struct pollfd pfd;
    struct can_frame cf;
    ssize_t n;
    int rc;

    pfd.fd = port->fd;
    pfd.events = POLLIN;
    pfd.revents = 0;
    rc = poll(&pfd, 1u, timeout_ms);
    if (rc < 0) {
        return (errno == EINTR) ? 0 : -1;
    }
    if (rc == 0) {
        return 0;
    }
    n = read(port->fd, &cf, sizeof cf);
    if (n < 0) {
        return ((errno == EINTR) || (errno == EAGAIN)) ? 0 : -1;
    }
    if ((size_t)n != sizeof cf) {
        return 0; /* not a classic CAN frame (no CAN FD on this socket): ignore */
    }
    f->is_extended = (cf.can_id & CAN_EFF_FLAG) != 0u;
    f->is_remote = (cf.can_id & CAN_RTR_FLAG) != 0u;
    f->is_error = (cf.can_id & CAN_ERR_FLAG) != 0u;
    f->id = cf.can_id & (f->is_extended ? CAN_EFF_MASK : CAN_SFF_MASK);
    f->len = (cf.can_dlc <= 8u) ? cf.can_dlc : 8u;
    (void)memcpy(f->data, cf.data, 8u);
    port->frames_rx++;
    return 1;
}

static int port_send(port_t *port, const fw_frame_t *fr)
{
    struct can_frame cf;
    int tries;

    (void)memset(&cf, 0, sizeof cf);
    cf.can_id = fr->id & CAN_SFF_MASK;
    cf.can_dlc = fr->len;
    (void)memcpy(cf.data, fr->data, fr->len);
    for (tries = 0; tries < 100; tries++) {
        if (write(port->fd, &cf, sizeof cf) == (ssize_t)sizeof cf) {
            port->frames_tx++;
            return 0;
        }
        if ((errno != ENOBUFS) && (errno != EAGAIN) && (errno != EINTR)) {
            break;
        }
        (void)poll(NULL, 0u, 1); /* tx queue full: wait 1 ms and retry */
    }
    (void)fprintf(stderr, "sil_node: write: %s\n", strerror(errno));
    return -1;
}

/* rig_link.c on this node's frame type: RigControl with the given command. */
static bool is_control(const rx_frame_t *f, uint8_t command)
{
    return rig_link_is_control(f->id, f->is_extended, f->is_remote, f->data, f->len, command);
}

/* rig_link.c on this node's frame type: an end-of-tick marker and its Seq. */
static bool marker_seq(const rx_frame_t *f, uint16_t *seq)
{
    return rig_link_marker_seq(f->id, f->is_extended, f->is_remote, f->data, f->len, seq);
}

/* A frame to the node; an XCP command's response goes out at once (any state). */
static int feed(fw_t *fw, port_t *port, const rx_frame_t *f)
{
    fw_frame_t reply;

    (void)fw_node_on_frame(fw, f->id, f->is_extended, f->is_remote, f->is_error, f->data, f->len);
    if (fw_node_reply(fw, &reply) != 0u) {
        return port_send(port, &reply);
    }
    return 0;
}

static int tick_and_send(fw_t *fw, port_t *port, uint32_t *ticks)
{
    fw_out_t out;
    fw_frame_t frames[FW_NODE_MAX_FRAMES];
    uint32_t n;
    uint32_t k;

    n = fw_node_tick(fw, &out, frames);
    (*ticks)++;
    for (k = 0u; k < n; k++) {
        if (port_send(port, &frames[k]) != 0) {
            return -1;
        }
    }
    return 0;
}

/* The answer to a RigControl START: one FwStatus (lockstep_firmware's fw.status()). */
static int answer_start(const fw_t *fw, port_t *port)
{
    fw_frame_t frame;

    (void)fw_node_status_frame(fw, &frame);
    return port_send(port, &frame);
}

/* rig.run _wait_start: RigControl START (answered). 1 started. */
static int wait_start(fw_t *fw, port_t *port, double timeout_s)
{
    const double end = now_s() + timeout_s;
    rx_frame_t f;
    int rc;

    while (!g_signal && now_s() < end) {
        rc = port_recv(port, POLL_MS, &f);
        if (rc < 0) {
            return -1;
        }
        if ((rc == 1) && is_control(&f, TLFM_RIG_CONTROL_RIG_CONTROL_COMMAND_START_CHOICE)) {
            return (answer_start(fw, port) == 0) ? 1 : -1;
        }
        if ((rc == 1) && (xcp_owns(f.id, f.is_extended, f.is_remote, f.is_error) != 0u) &&
            (feed(fw, port, &f) != 0)) {
            return -1; /* the XCP slave answers before START too */
        }
    }
    return 0;
}

/* rig.hil.loops lockstep_firmware: one tick per new end-of-tick marker; START answered. */
static const char *lockstep(fw_t *fw, port_t *port, double idle_s, uint32_t *ticks)
{
    double last = now_s();
    bool ticked = false;
    uint16_t ticked_seq = 0u; /* Seq of the marker of the latest tick */
    uint16_t seq;
    rx_frame_t f;
    int rc;

    while (!g_signal) {
        rc = port_recv(port, POLL_MS, &f);
        if (rc < 0) {
            return "socket error";
        }
        if (rc == 0) {
            if ((now_s() - last) > idle_s) {
                return "idle";
            }
            continue;
        }
        last = now_s();
        if (is_control(&f, TLFM_RIG_CONTROL_RIG_CONTROL_COMMAND_STOP_CHOICE)) {
            return "stop";
        }
        if (marker_seq(&f, &seq)) { /* the clock, not input for fw_rx */
            if ((!ticked || (seq != ticked_seq)) && (tick_and_send(fw, port, ticks) != 0)) {
                return "socket error";
            }
            ticked = true;
            ticked_seq = seq;
            continue;
        }
        if (feed(fw, port, &f) != 0) {
            return "socket error";
        }
        if (is_control(&f, TLFM_RIG_CONTROL_RIG_CONTROL_COMMAND_START_CHOICE) &&
            answer_start(fw, port) != 0) {
            return "socket error";
        }
    }
    return "interrupted";
}

static int parse_seconds(const char *opt, const char *text, double *out)
{
    char *end;
    double v = strtod(text, &end);
    if ((end == text) || (*end != '\0') || !(v > 0.0)) {
        (void)fprintf(stderr, "sil_node: %s %s: must be a number of seconds > 0\n", opt, text);
        return -1;
    }
    *out = v;
    return 0;
}

int main(int argc, char **argv)
{
    static const smc_q15_t gains = SMC_GAINS_PAPER;
    const fw_config_t cfg = {3u, true, 10u, XCP_MAX_DTO_DEFAULT}; /* FwConfig() */
    static fw_t fw;
    port_t port;
    double start_timeout_s = DEFAULT_START_TIMEOUT_S;
    double idle_s = DEFAULT_IDLE_S;
    const char *iface = NULL;
    const char *ended;
    uint32_t ticks = 0u;
    uint32_t i;
    int a;
    int rc;

    for (a = 1; a < argc; a++) {
        if ((strcmp(argv[a], "--start-timeout") == 0) && ((a + 1) < argc)) {
            if (parse_seconds(argv[a], argv[a + 1], &start_timeout_s) != 0) {
                return 2;
            }
            a++;
        } else if ((strcmp(argv[a], "--idle") == 0) && ((a + 1) < argc)) {
            if (parse_seconds(argv[a], argv[a + 1], &idle_s) != 0) {
                return 2;
            }
            a++;
        } else if ((argv[a][0] != '-') && (iface == NULL)) {
            iface = argv[a];
        } else {
            iface = NULL;
            break;
        }
    }
    if (iface == NULL) {
        (void)fprintf(stderr, "usage: sil_node IFACE [--start-timeout S] [--idle S]\n");
        return 2;
    }
    signal(SIGINT, on_signal);
    signal(SIGTERM, on_signal);
    if (fw_init(&fw, &cfg, &gains) != 0) {
        (void)fprintf(stderr, "sil_node: bad firmware config\n");
        return 2;
    }
    if (port_open(&port, iface) != 0) {
        return 2;
    }
    (void)printf("ready\n");
    (void)fflush(stdout);
    rc = wait_start(&fw, &port, start_timeout_s);
    if (rc < 0) {
        ended = "socket error";
    } else if (rc == 0) {
        ended = g_signal ? "interrupted" : "no plant";
    } else {
        ended = lockstep(&fw, &port, idle_s, &ticks);
    }
    close(port.fd);
    (void)printf("sil_node: ended %s; ticks %u, frames rx %u tx %u; state %u fault %u; rx_ok %u, "
                 "lost %u, trips %u, sat %u; rejected:",
                 ended, (unsigned)ticks, (unsigned)port.frames_rx, (unsigned)port.frames_tx,
                 (unsigned)fw.state, (unsigned)fw.fault_code, (unsigned)fw.rx_ok,
                 (unsigned)fw.lost_frames, (unsigned)fw.trips, (unsigned)fw.smc.sat_count);
    for (i = 1u; i < N_REASONS; i++) {
        (void)printf(" %u", (unsigned)fw.rejects[i]);
    }
    (void)printf("\n");
    (void)fflush(stdout);
    if (g_signal != 0) {
        return 128 + (int)g_signal;
    }
    if (strcmp(ended, "socket error") == 0) {
        return 2;
    }
    return (strcmp(ended, "no plant") == 0) ? 1 : 0;
}
