/**
 * @file xcp.h
 * @brief XCP-on-CAN slave of the firmware: C twin of firmware_model/xcp.py.
 *
 * Bus-free and clock-free: a command (CTO) in, its response out (xcp_on_cto); at a
 * tick boundary a committed calibration set into the controller (xcp_take); after
 * the tick its values onto the measurement page (xcp_meas_put, from fw_node.c) and
 * the DTOs of the running DAQ lists out (xcp_event). The memory map, the CAN IDs and
 * the commit point are firmware_model/xcp_map.py's (generated into xcp_map.h); the
 * protocol's rules are in firmware_model/xcp.py's docstring, which this file follows
 * function for function.
 *
 * Per-tick work: xcp_take decodes the 41-byte page once when a set was committed;
 * xcp_event sends at most max_dto (<= XCP_MAX_DTO_PER_TICK = 8) DTOs of at most 7
 * entries and 7 bytes each. No loop depends on a value from the bus.
 */
#ifndef XCP_H
#define XCP_H

#include <stdbool.h>
#include <stdint.h>

#include "smc_q15.h"
#include "xcp_map.h"

#ifdef __cplusplus
extern "C" {
#endif

#define XCP_MAX_CTO 8u           /**< bytes of a CTO and of a DTO on classic CAN */
#define XCP_MAX_DTO_DEFAULT 4u   /**< DTOs a tick may send unless configured */

/** The slave's state (Python: Xcp). */
typedef struct {
    uint8_t max_dto;                               /**< most DTOs a tick, 1..XCP_MAX_DTO_PER_TICK */
    uint8_t connected;                             /**< a master is connected */
    uint8_t locked;                                /**< resource bits still locked */
    uint8_t seed_resource;                         /**< the pending seed's resource, 0 if none */
    uint8_t xcp_page;                              /**< page UPLOAD reads, DOWNLOAD writes */
    uint8_t alloc;                                 /**< the DAQ allocation's step */
    uint8_t n_daq;                                 /**< DAQ lists allocated */
    uint8_t n_odt;                                 /**< ODTs allocated, over all lists */
    uint8_t n_entry;                               /**< ODT entries allocated */
    uint8_t ptr_valid;                             /**< SET_DAQ_PTR done, entry in its ODT */
    uint8_t ptr_daq;                               /**< DAQ pointer: list */
    uint8_t ptr_odt;                               /**< ODT, relative to its list */
    uint8_t ptr_entry;                             /**< entry, relative to its ODT */
    uint8_t res_len;                               /**< 0 (no response) or XCP_MAX_CTO */
    uint32_t seed_state;                           /**< xorshift32 state */
    uint32_t seed;                                 /**< the seed handed out */
    uint32_t mta;                                  /**< memory transfer address */
    uint32_t cal_commits;                          /**< calibration sets taken (wraps) */
    uint32_t clock;                                /**< event 0 cycles: the DAQ timestamp */
    uint8_t *cal_work;                             /**< page 0 as the master sees it */
    uint8_t cal_run[XCP_CAL_SIZE];                 /**< the set the controller runs */
    uint8_t cal_ref[XCP_CAL_SIZE];                 /**< page 1: the build's gains */
    uint8_t *meas;                                 /**< the last tick's values */
    uint8_t daq_first_odt[XCP_MAX_DAQ];            /**< a list's first ODT: its first PID */
    uint8_t daq_odt_count[XCP_MAX_DAQ];            /**< a list's ODTs */
    uint8_t daq_mode[XCP_MAX_DAQ];                 /**< SET_DAQ_LIST_MODE's mode */
    uint8_t daq_running[XCP_MAX_DAQ];              /**< the list sends at each tick */
    uint8_t daq_selected[XCP_MAX_DAQ];             /**< START_STOP_DAQ_LIST select */
    uint8_t odt_first_entry[XCP_MAX_DTO_PER_TICK]; /**< an ODT's first entry */
    uint8_t odt_entry_count[XCP_MAX_DTO_PER_TICK]; /**< an ODT's entries */
    uint8_t entry_size[XCP_MAX_ODT_ENTRIES];       /**< bytes, 0 until WRITE_DAQ */
    uint32_t entry_addr[XCP_MAX_ODT_ENTRIES];      /**< an entry's XCP address */
    uint8_t res[XCP_MAX_CTO];                      /**< the response to the last command */
    uint8_t cal_work_ram[XCP_CAL_SIZE];            /**< cal_work's storage unless xcp_use_pages */
    uint8_t meas_ram[XCP_MEAS_SIZE];               /**< meas's storage unless xcp_use_pages */
} xcp_t;

/** One classic CAN frame to send (11-bit ID, data frame); fw_node.h's fw_frame_t. */
typedef struct {
    uint32_t id;
    uint8_t len;
    uint8_t data[XCP_MAX_CTO];
} xcp_frame_t;

/**
 * @brief A slave, disconnected and locked, whose reference and working pages hold smc's gains.
 * @param[out] x        the slave
 * @param[in]  max_dto  the most DTOs a tick may send, 1..XCP_MAX_DTO_PER_TICK
 * @param[in]  smc      the controller whose coefficients are the reference page
 * @return 0, or -1 if max_dto is out of range (x is then untouched)
 *
 * Scaling and Overflow Behavior: none; the Q15 coefficients are stored little-endian.
 */
int xcp_init(xcp_t *x, uint8_t max_dto, const smc_q15_t *smc);

/**
 * @brief Put the working page and the measurement page where the caller wants them.
 * @param[in,out] x         the slave (after xcp_init); both pages' contents move along
 * @param[out]    cal_work  XCP_CAL_SIZE bytes: the image's .xcp_cal object
 * @param[out]    meas      XCP_MEAS_SIZE bytes: the image's .xcp_meas object
 *
 * xcp_init points both pages at storage inside xcp_t (a host, the SIL node, the twin); an
 * image that links them at the map's addresses (fixed-address sections, so the A2L does
 * not change with the toolchain) calls this once after fw_init.
 *
 * Scaling and Overflow Behavior: none; copies bytes.
 */
void xcp_use_pages(xcp_t *x, uint8_t *cal_work, uint8_t *meas);

/**
 * @brief Whether a frame is XCP's (a standard data frame on an XCP ID): never fw_rx's.
 * @param[in] can_id       arbitration ID
 * @param[in] is_extended  29-bit ID
 * @param[in] is_remote    remote frame
 * @param[in] is_error     error frame
 * @return 1 for XCP_CMD_ID, XCP_RES_ID and the DAQ IDs, else 0
 *
 * Scaling and Overflow Behavior: none; compares.
 */
uint8_t xcp_owns(uint32_t can_id, bool is_extended, bool is_remote, bool is_error);

/**
 * @brief CRC-32 (XCP_CRC_32, zlib's) of a mapped range.
 * @param[in] x     the slave
 * @param[in] area  the range's area (mem_area's answer)
 * @param[in] addr  first XCP address
 * @param[in] size  bytes, within the area
 * @return the CRC
 *
 * Scaling and Overflow Behavior: unsigned 32-bit, bitwise (8 steps a byte, no table).
 */
uint32_t xcp_crc32(const xcp_t *x, uint8_t area, uint32_t addr, uint32_t size);

/**
 * @brief Handle one command (CTO) and build its response in x->res.
 * @param[in,out] x     the slave
 * @param[in]     data  the CTO, len bytes
 * @param[in]     len   1..8 (anything else is not a CTO and is ignored)
 * @return the response's length: XCP_MAX_CTO, or 0 when there is none (DISCONNECTED)
 *
 * Scaling and Overflow Behavior: addresses and sizes are uint32_t, checked against
 * the map before any access (size <= area first, then addr - base <= area - size:
 * nothing wraps); counters wrap as their types do. A refused command changes nothing.
 */
uint8_t xcp_on_cto(xcp_t *x, const uint8_t *data, uint8_t len);

/**
 * @brief At a tick boundary: take a committed working page into smc, whole.
 * @param[in,out] x    the slave
 * @param[in,out] smc  the controller; its link coefficients are replaced
 * @return 1 if a set was taken, else 0
 *
 * Scaling and Overflow Behavior: the page's fields were range-checked when written,
 * so every coefficient is within smc_link_q15_t's documented range.
 */
uint8_t xcp_take(xcp_t *x, smc_q15_t *smc);

/**
 * @brief Store one measurement at its address on the measurement page.
 * @param[in,out] x        the slave
 * @param[in]     address  an XCP_MEAS_* address
 * @param[in]     value    the value, converted to uint32_t (two's complement)
 * @param[in]     size     its C type's size: 1, 2 or 4
 *
 * Scaling and Overflow Behavior: the low size bytes, little-endian.
 */
void xcp_meas_put(xcp_t *x, uint32_t address, uint32_t value, uint8_t size);

/**
 * @brief Event channel 0, once per tick after the measurement page is written: the DTOs.
 * @param[in,out] x     the slave; its clock advances by one
 * @param[out]    dtos  XCP_MAX_DTO_PER_TICK slots (fw_node_tick's frames after the control ones)
 * @return DTOs written, at most x->max_dto
 *
 * Scaling and Overflow Behavior: the clock wraps at 2**32.
 */
uint32_t xcp_event(xcp_t *x, xcp_frame_t dtos[XCP_MAX_DTO_PER_TICK]);

#ifdef __cplusplus
}
#endif

#endif /* XCP_H */
