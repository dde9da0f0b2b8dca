/**
 * @file abi.c
 * @brief Struct sizes and offsets of the C twin, for ctypes and for tools/port_report.py.
 *
 * Two forms of each size: a uint32_t constant (ctypes reads it with
 * c_uint32.in_dll) and a byte array whose symbol size is the struct size
 * (nm --print-size reads it from a cross-compiled object without running it).
 */
#include <stddef.h>
#include <stdint.h>

#include "../fw.h"
#include "../fw_node.h"
#include "../smc_q15.h"

#define ABI_SIZE(type) \
    const uint32_t abi_sizeof_##type = (uint32_t)sizeof(type); \
    const uint8_t abi_bytes_##type[sizeof(type)] = {0}

#define ABI_OFFSET(type, field) \
    const uint32_t abi_offsetof_##type##_##field = (uint32_t)offsetof(type, field)

ABI_SIZE(smc_link_q15_t);
ABI_SIZE(smc_q15_t);
ABI_SIZE(smc_law_out_q15_t);
ABI_SIZE(smc_out_q15_t);
ABI_SIZE(fw_config_t);
ABI_SIZE(fw_link_t);
ABI_SIZE(fw_t);
ABI_SIZE(fw_out_t);
ABI_SIZE(fw_status_t);
ABI_SIZE(fw_frame_t);
ABI_SIZE(xcp_t);

ABI_OFFSET(smc_q15_t, ticks);
ABI_OFFSET(smc_q15_t, sat_count);
ABI_OFFSET(smc_law_out_q15_t, acc);
ABI_OFFSET(fw_t, smc);
ABI_OFFSET(fw_t, link1);
ABI_OFFSET(fw_t, link2);
ABI_OFFSET(fw_t, ticks);
ABI_OFFSET(fw_t, rejects);
ABI_OFFSET(fw_t, trip_tick);
ABI_OFFSET(fw_t, xcp);
ABI_OFFSET(xcp_t, seed_state);
ABI_OFFSET(xcp_t, cal_work);
ABI_OFFSET(xcp_t, entry_addr);
ABI_OFFSET(xcp_t, res);
