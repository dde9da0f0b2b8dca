/**
 * @file xcp.c
 * @brief The XCP-on-CAN slave (firmware_model/xcp.py) in C, function for function.
 */
#include "xcp.h"

#include "xcp_key.h"

#define PID_RES 0xFFu
#define PID_ERR 0xFEu

#define CMD_CONNECT 0xFFu
#define CMD_DISCONNECT 0xFEu
#define CMD_GET_STATUS 0xFDu
#define CMD_SYNCH 0xFCu
#define CMD_GET_COMM_MODE_INFO 0xFBu
#define CMD_GET_ID 0xFAu
#define CMD_GET_SEED 0xF8u
#define CMD_UNLOCK 0xF7u
#define CMD_SET_MTA 0xF6u
#define CMD_UPLOAD 0xF5u
#define CMD_SHORT_UPLOAD 0xF4u
#define CMD_BUILD_CHECKSUM 0xF3u
#define CMD_TRANSPORT_LAYER 0xF2u
#define CMD_DOWNLOAD 0xF0u
#define CMD_SET_CAL_PAGE 0xEBu
#define CMD_GET_CAL_PAGE 0xEAu
#define CMD_SET_DAQ_PTR 0xE2u
#define CMD_WRITE_DAQ 0xE1u
#define CMD_SET_DAQ_LIST_MODE 0xE0u
#define CMD_START_STOP_DAQ_LIST 0xDEu
#define CMD_START_STOP_SYNCH 0xDDu
#define CMD_GET_DAQ_CLOCK 0xDCu
#define CMD_GET_DAQ_PROCESSOR_INFO 0xDAu
#define CMD_GET_DAQ_RESOLUTION_INFO 0xD9u
#define CMD_GET_DAQ_EVENT_INFO 0xD7u
#define CMD_FREE_DAQ 0xD6u
#define CMD_ALLOC_DAQ 0xD5u
#define CMD_ALLOC_ODT 0xD4u
#define CMD_ALLOC_ODT_ENTRY 0xD3u

#define ERR_CMD_SYNCH 0x00u
#define ERR_CMD_BUSY 0x10u
#define ERR_DAQ_ACTIVE 0x11u
#define ERR_CMD_UNKNOWN 0x20u
#define ERR_CMD_SYNTAX 0x21u
#define ERR_OUT_OF_RANGE 0x22u
#define ERR_WRITE_PROTECTED 0x23u
#define ERR_ACCESS_DENIED 0x24u
#define ERR_ACCESS_LOCKED 0x25u
#define ERR_PAGE_NOT_VALID 0x26u
#define ERR_MODE_NOT_VALID 0x27u
#define ERR_SEGMENT_NOT_VALID 0x28u
#define ERR_SEQUENCE 0x29u
#define ERR_DAQ_CONFIG 0x2Au
#define ERR_MEMORY_OVERFLOW 0x30u

#define TL_GET_SLAVE_ID 0xFFu
#define TL_GET_DAQ_ID 0xFEu

#define OK 0x100u /* a handler succeeded (XCP's codes are 0x00..0xFF) */

#define PROTOCOL_VERSION 1u
#define TRANSPORT_VERSION 1u
#define RESOURCES (XCP_RESOURCE_CAL_PAG | XCP_RESOURCE_DAQ)
#define COMM_MODE_BASIC 0x80u
#define DRIVER_VERSION 0x10u
#define CHECKSUM_CRC_32 0x09u
#define SESSION_DAQ_RUNNING 0x40u
#define DAQ_PROPERTIES 0x21u /* dynamic, PID_OFF supported; no prescaler, no timestamps */
#define DAQ_KEY_BYTE 0x00u
#define TIMESTAMP_MODE 0x00u /* no DTO timestamps */
#define EVENT_PROPERTIES 0x84u
#define EVENT_CYCLE 1u
#define EVENT_UNIT 6u
#define EVENT_PRIORITY 0xFFu
#define MODE_PID_OFF 0x20u
#define ODT_BYTES 7u         /* data bytes of a DTO after its PID */
#define ODT_BYTES_PID_OFF 8u /* ... without one */
#define PAGE_ECU 0x01u
#define PAGE_XCP 0x02u
#define PAGE_ALL 0x80u
#define N_PAGES 2u
#define SEED_INIT 0x2545F491u
#define RESOURCE_STIM 0x08u
#define RESOURCE_PGM 0x10u

#define ALLOC_FREE 0u
#define ALLOC_DAQ 1u
#define ALLOC_ODT 2u
#define ALLOC_ENTRY 3u

#define AREA_NONE 0u
#define AREA_CAL 1u
#define AREA_MEAS 2u
#define AREA_ID 3u

#define COMMIT_OFF (XCP_CAL_COMMIT - XCP_CAL_BASE)

/* A calibration field: offset in a link record, size, signed, raw range (xcp_map.LINK_FIELDS). */
typedef struct {
    uint8_t offset;
    uint8_t size;
    uint8_t is_signed;
    int32_t lo;
    int32_t hi;
} cal_field_t;

static const cal_field_t FIELDS[XCP_N_FIELDS] = XCP_CAL_FIELDS_INIT;

Q15_STATIC_ASSERT(XCP_LINK_SIZE == sizeof(smc_link_q15_t), "the page's link record is the struct");
Q15_STATIC_ASSERT(XCP_MAX_ODT_ENTRIES <= 255u, "entry indices are uint8_t");

static void le_put(uint8_t *buf, uint32_t offset, uint32_t value, uint8_t size)
{
    uint32_t i = 0u;

    while (i < size) {
        buf[offset + i] = (uint8_t)((value >> (8u * i)) & 0xFFu);
        i++;
    }
}

static uint32_t le_get(const uint8_t *buf, uint32_t offset, uint8_t size)
{
    uint32_t v = 0u;
    uint32_t i = 0u;

    while (i < size) {
        v = v | ((uint32_t)buf[offset + i] << (8u * i));
        i++;
    }
    return v;
}

/* int16_t of a uint16_t, sign-extended explicitly (no implementation-defined cast). */
static int32_t as_s16(uint32_t v)
{
    const uint32_t biased = v ^ 0x8000u; /* 0..65535 */

    return (int32_t)biased - 0x8000;
}

/* Zero n bytes (words) through a volatile pointer, so that no compiler turns the loop into a
 * memset call: the image links no library (target/startup.c does the same). */
static void zero_u8(volatile uint8_t *p, uint32_t n)
{
    uint32_t i;

    for (i = 0u; i < n; i++) {
        p[i] = 0u;
    }
}

static void zero_u32(volatile uint32_t *p, uint32_t n)
{
    uint32_t i;

    for (i = 0u; i < n; i++) {
        p[i] = 0u;
    }
}

static void cal_link_put(uint8_t *page, uint32_t base, const smc_link_q15_t *c)
{
    le_put(page, base + 0u, (uint32_t)(int32_t)c->thd_fract, 2u);
    le_put(page, base + 2u, c->thd_rshift, 1u);
    le_put(page, base + 4u, (uint32_t)(int32_t)c->ph_fract, 2u);
    le_put(page, base + 6u, c->ph_rshift, 1u);
    le_put(page, base + 8u, (uint32_t)(int32_t)c->zeta_fract, 2u);
    le_put(page, base + 10u, c->zeta_lshift, 1u);
    le_put(page, base + 11u, c->zeta_rshift, 1u);
    le_put(page, base + 12u, (uint32_t)(int32_t)c->k_sw, 2u);
    le_put(page, base + 14u, (uint32_t)(int32_t)c->u_lim, 2u);
    le_put(page, base + 16u, (uint32_t)(int32_t)c->bl_fract, 2u);
    le_put(page, base + 18u, c->bl_rshift, 1u);
}

static void cal_link_get(const uint8_t *page, uint32_t base, smc_link_q15_t *c)
{
    c->thd_fract = (q15_t)as_s16(le_get(page, base + 0u, 2u));
    c->thd_rshift = page[base + 2u];
    c->ph_fract = (q15_t)as_s16(le_get(page, base + 4u, 2u));
    c->ph_rshift = page[base + 6u];
    c->zeta_fract = (q15_t)as_s16(le_get(page, base + 8u, 2u));
    c->zeta_lshift = page[base + 10u];
    c->zeta_rshift = page[base + 11u];
    c->k_sw = (q15_t)as_s16(le_get(page, base + 12u, 2u));
    c->u_lim = (q15_t)as_s16(le_get(page, base + 14u, 2u));
    c->bl_fract = (q15_t)as_s16(le_get(page, base + 16u, 2u));
    c->bl_rshift = page[base + 18u];
}

static void copy_page(uint8_t *dst, const uint8_t *src)
{
    uint32_t i = 0u;

    while (i < XCP_CAL_SIZE) {
        dst[i] = src[i];
        i++;
    }
}

static void daq_free(xcp_t *x);

int xcp_init(xcp_t *x, uint8_t max_dto, const smc_q15_t *smc)
{
    if ((max_dto < 1u) || (max_dto > XCP_MAX_DTO_PER_TICK)) {
        return -1;
    }
    x->max_dto = max_dto;
    x->connected = 0u;
    x->locked = RESOURCES;
    x->seed_resource = 0u;
    x->xcp_page = 0u;
    x->res_len = 0u;
    x->seed_state = SEED_INIT;
    x->seed = 0u;
    x->mta = 0u;
    x->cal_commits = 0u;
    x->clock = 0u;
    x->cal_work = x->cal_work_ram;
    x->meas = x->meas_ram;
    zero_u8(x->cal_ref, XCP_CAL_SIZE);
    zero_u8(x->meas, XCP_MEAS_SIZE);
    daq_free(x); /* no DAQ lists, ODTs or entries allocated, no DAQ pointer */
    zero_u8(x->res, XCP_MAX_CTO);
    cal_link_put(x->cal_ref, 0u, &smc->link1);
    cal_link_put(x->cal_ref, XCP_LINK_SIZE, &smc->link2);
    copy_page(x->cal_run, x->cal_ref);
    copy_page(x->cal_work, x->cal_ref);
    return 0;
}

void xcp_use_pages(xcp_t *x, uint8_t *cal_work, uint8_t *meas)
{
    uint32_t i;

    copy_page(cal_work, x->cal_work);
    for (i = 0u; i < XCP_MEAS_SIZE; i++) {
        meas[i] = x->meas[i];
    }
    x->cal_work = cal_work;
    x->meas = meas;
}

uint8_t xcp_owns(uint32_t can_id, bool is_extended, bool is_remote, bool is_error)
{
    if (is_extended || is_remote || is_error) {
        return 0u;
    }
    if ((can_id == XCP_CMD_ID) || (can_id == XCP_RES_ID)) {
        return 1u;
    }
    if ((can_id >= XCP_DAQ_ID0) && (can_id <= (XCP_DAQ_ID0 + XCP_MAX_DAQ - 1u))) {
        return 1u;
    }
    return 0u;
}

/* 1 if [addr, addr + n) lies wholly in [base, base + size); size first: nothing wraps. */
static uint8_t in_area(uint32_t addr, uint32_t n, uint32_t base, uint32_t size)
{
    if ((addr >= base) && (n <= size) && ((addr - base) <= (size - n))) {
        return 1u;
    }
    return 0u;
}

/* The area [addr, addr + n) lies in wholly, AREA_NONE if none. */
static uint8_t mem_area(uint32_t addr, uint32_t n)
{
    if (in_area(addr, n, XCP_CAL_BASE, XCP_CAL_SIZE) != 0u) {
        return AREA_CAL;
    }
    if (in_area(addr, n, XCP_MEAS_BASE, XCP_MEAS_SIZE) != 0u) {
        return AREA_MEAS;
    }
    if (in_area(addr, n, XCP_ID_BASE, XCP_ID_SIZE) != 0u) {
        return AREA_ID;
    }
    return AREA_NONE;
}

static uint8_t mem_byte(const xcp_t *x, uint8_t area, uint32_t addr)
{
    static const uint8_t ID_AREA[XCP_ID_SIZE] = XCP_ID_AREA_INIT;

    if (area == AREA_CAL) {
        if (x->xcp_page == 0u) {
            return x->cal_work[addr - XCP_CAL_BASE];
        }
        return x->cal_ref[addr - XCP_CAL_BASE];
    }
    if (area == AREA_MEAS) {
        return x->meas[addr - XCP_MEAS_BASE];
    }
    return ID_AREA[addr - XCP_ID_BASE];
}

static void mem_read(const xcp_t *x, uint8_t area, uint32_t addr, uint8_t *dst, uint32_t pos,
                     uint32_t n)
{
    uint32_t i = 0u;

    while (i < n) {
        dst[pos + i] = mem_byte(x, area, addr + i);
        i++;
    }
}

static void res_clear(xcp_t *x)
{
    uint32_t i = 0u;

    while (i < XCP_MAX_CTO) {
        x->res[i] = 0u;
        i++;
    }
    x->res[0] = PID_RES;
    x->res_len = XCP_MAX_CTO;
}

/* The working page back to the running set, unless it is committed (answered: it runs). */
static void discard_staged(xcp_t *x)
{
    if (x->cal_work[COMMIT_OFF] != XCP_COMMIT_REQUEST) {
        copy_page(x->cal_work, x->cal_run);
    }
}

/* No DAQ pointer: WRITE_DAQ wants a SET_DAQ_PTR first. */
static void daq_ptr_clear(xcp_t *x)
{
    x->ptr_valid = 0u;
    x->ptr_daq = 0u;
    x->ptr_odt = 0u;
    x->ptr_entry = 0u;
}

static void daq_free(xcp_t *x)
{
    zero_u8(x->daq_first_odt, XCP_MAX_DAQ);
    zero_u8(x->daq_odt_count, XCP_MAX_DAQ);
    zero_u8(x->daq_mode, XCP_MAX_DAQ);
    zero_u8(x->daq_running, XCP_MAX_DAQ);
    zero_u8(x->daq_selected, XCP_MAX_DAQ);
    zero_u8(x->odt_first_entry, XCP_MAX_DTO_PER_TICK);
    zero_u8(x->odt_entry_count, XCP_MAX_DTO_PER_TICK);
    zero_u32(x->entry_addr, XCP_MAX_ODT_ENTRIES);
    zero_u8(x->entry_size, XCP_MAX_ODT_ENTRIES);
    x->n_daq = 0u;
    x->n_odt = 0u;
    x->n_entry = 0u;
    daq_ptr_clear(x);
    x->alloc = ALLOC_FREE;
}

static void session_start(xcp_t *x)
{
    x->connected = 1u;
    x->locked = RESOURCES;
    x->seed_resource = 0u;
    x->mta = 0u;
    x->xcp_page = 0u;
    daq_free(x);
    discard_staged(x);
}

static void session_end(xcp_t *x)
{
    x->connected = 0u;
    x->locked = RESOURCES;
    x->seed_resource = 0u;
    x->xcp_page = 0u;
    daq_free(x);
    discard_staged(x);
}

static uint16_t cmd_connect(xcp_t *x, uint8_t n)
{
    if (n < 2u) {
        return ERR_CMD_SYNTAX;
    }
    session_start(x);
    x->res[1] = RESOURCES;
    x->res[2] = COMM_MODE_BASIC;
    x->res[3] = XCP_MAX_CTO;
    le_put(x->res, 4u, XCP_MAX_CTO, 2u); /* MAX_DTO */
    x->res[6] = PROTOCOL_VERSION;
    x->res[7] = TRANSPORT_VERSION;
    return OK;
}

static uint16_t cmd_get_status(xcp_t *x)
{
    uint8_t running = 0u;
    uint32_t i = 0u;

    while (i < XCP_MAX_DAQ) {
        running = running | x->daq_running[i];
        i++;
    }
    x->res[1] = (running != 0u) ? SESSION_DAQ_RUNNING : 0u;
    x->res[2] = x->locked;
    return OK;
}

static uint16_t cmd_get_comm_mode_info(xcp_t *x)
{
    x->res[7] = DRIVER_VERSION;
    return OK;
}

static uint16_t cmd_get_id(xcp_t *x, const uint8_t *d, uint8_t n)
{
    static const uint8_t ID_TYPES[XCP_N_IDS] = XCP_ID_TYPES_INIT;
    static const uint8_t ID_OFFSETS[XCP_N_IDS] = XCP_ID_OFFSETS_INIT;
    static const uint8_t ID_LENGTHS[XCP_N_IDS] = XCP_ID_LENGTHS_INIT;
    uint32_t i = 0u;

    if (n < 2u) {
        return ERR_CMD_SYNTAX;
    }
    while (i < XCP_N_IDS) {
        if (d[1] == ID_TYPES[i]) {
            x->mta = XCP_ID_BASE + ID_OFFSETS[i];
            le_put(x->res, 4u, ID_LENGTHS[i], 4u);
            return OK; /* transfer mode 0: the master UPLOADs from the MTA */
        }
        i++;
    }
    return ERR_OUT_OF_RANGE; /* not available (pyxcp's id_scanner goes on) */
}

static uint32_t next_seed(xcp_t *x)
{
    uint32_t s = x->seed_state; /* xorshift32 */

    s = s ^ (s << 13);
    s = s ^ (s >> 17);
    s = s ^ (s << 5);
    x->seed_state = s;
    return s;
}

static uint16_t cmd_get_seed(xcp_t *x, const uint8_t *d, uint8_t n)
{
    if (n < 3u) {
        return ERR_CMD_SYNTAX;
    }
    if (d[1] > 1u) {
        return ERR_OUT_OF_RANGE;
    }
    if (d[1] == 1u) { /* remaining part: the whole seed went out in the first */
        if (x->seed_resource == 0u) {
            return ERR_SEQUENCE;
        }
        return OK;
    }
    if ((d[2] != XCP_RESOURCE_CAL_PAG) && (d[2] != XCP_RESOURCE_DAQ) && (d[2] != RESOURCE_STIM) &&
        (d[2] != RESOURCE_PGM)) {
        return ERR_OUT_OF_RANGE;
    }
    if ((x->locked & d[2]) == 0u) {
        x->seed_resource = 0u;
        return OK; /* not locked: seed length 0 */
    }
    x->seed = next_seed(x);
    x->seed_resource = d[2];
    x->res[1] = XCP_SEED_LEN;
    le_put(x->res, 2u, x->seed, XCP_SEED_LEN);
    return OK;
}

static uint16_t cmd_unlock(xcp_t *x, const uint8_t *d, uint8_t n)
{
    if (n < 2u) {
        return ERR_CMD_SYNTAX;
    }
    if (x->seed_resource == 0u) {
        return ERR_SEQUENCE;
    }
    if ((d[1] != XCP_KEY_LEN) || (n < (2u + XCP_KEY_LEN))) {
        return ERR_CMD_SYNTAX;
    }
    if (le_get(d, 2u, XCP_KEY_LEN) != xcp_key(x->seed_resource, x->seed)) {
        session_end(x); /* a wrong key drops the session */
        return ERR_ACCESS_LOCKED;
    }
    x->locked = (uint8_t)(x->locked & (uint8_t)~x->seed_resource);
    x->seed_resource = 0u;
    x->res[1] = x->locked;
    return OK;
}

static uint16_t cmd_set_mta(xcp_t *x, const uint8_t *d, uint8_t n)
{
    if (n < 8u) {
        return ERR_CMD_SYNTAX;
    }
    if (d[3] != 0u) {
        return ERR_OUT_OF_RANGE; /* address extension 0 only */
    }
    x->mta = le_get(d, 4u, 4u);
    return OK;
}

static uint16_t upload_from(xcp_t *x, uint32_t addr, uint8_t size)
{
    uint8_t area;

    if ((size < 1u) || (size > (XCP_MAX_CTO - 1u))) {
        return ERR_OUT_OF_RANGE;
    }
    area = mem_area(addr, size);
    if (area == AREA_NONE) {
        return ERR_ACCESS_DENIED;
    }
    mem_read(x, area, addr, x->res, 1u, size);
    x->mta = addr + size;
    return OK;
}

static uint16_t cmd_upload(xcp_t *x, const uint8_t *d, uint8_t n)
{
    if (n < 2u) {
        return ERR_CMD_SYNTAX;
    }
    return upload_from(x, x->mta, d[1]);
}

static uint16_t cmd_short_upload(xcp_t *x, const uint8_t *d, uint8_t n)
{
    if (n < 8u) {
        return ERR_CMD_SYNTAX;
    }
    if (d[3] != 0u) {
        return ERR_OUT_OF_RANGE;
    }
    return upload_from(x, le_get(d, 4u, 4u), d[1]);
}

uint32_t xcp_crc32(const xcp_t *x, uint8_t area, uint32_t addr, uint32_t size)
{
    uint32_t crc = 0xFFFFFFFFu;
    uint32_t i = 0u;
    uint32_t k;

    while (i < size) {
        crc = crc ^ mem_byte(x, area, addr + i);
        k = 0u;
        while (k < 8u) {
            if ((crc & 1u) != 0u) {
                crc = (crc >> 1) ^ 0xEDB88320u;
            } else {
                crc = crc >> 1;
            }
            k++;
        }
        i++;
    }
    return crc ^ 0xFFFFFFFFu;
}

static uint16_t cmd_build_checksum(xcp_t *x, const uint8_t *d, uint8_t n)
{
    uint32_t size;
    uint8_t area;

    if (n < 8u) {
        return ERR_CMD_SYNTAX;
    }
    size = le_get(d, 4u, 4u);
    if ((size < 1u) || (size > (XCP_CAL_SIZE + XCP_MEAS_SIZE + XCP_ID_SIZE))) {
        return ERR_OUT_OF_RANGE;
    }
    area = mem_area(x->mta, size);
    if (area == AREA_NONE) {
        return ERR_ACCESS_DENIED;
    }
    x->res[1] = CHECKSUM_CRC_32;
    le_put(x->res, 4u, xcp_crc32(x, area, x->mta, size), 4u);
    x->mta = x->mta + size;
    return OK;
}

/* The field starting at a page offset (its FIELDS index), XCP_N_FIELDS for padding, -1 inside. */
static int32_t field_at(uint32_t offset)
{
    uint32_t base = 0u;
    uint32_t rel;
    uint32_t i = 0u;

    if (offset >= XCP_LINK_SIZE) {
        base = XCP_LINK_SIZE;
    }
    rel = offset - base;
    while (i < XCP_N_FIELDS) {
        if (FIELDS[i].offset == rel) {
            return (int32_t)i;
        }
        if ((rel > FIELDS[i].offset) && (rel < ((uint32_t)FIELDS[i].offset + FIELDS[i].size))) {
            return -1;
        }
        i++;
    }
    return (int32_t)XCP_N_FIELDS;
}

/* OK if d[2 .. 2 + size) covers whole fields from page offset off, each in range; padding 0. */
static uint16_t check_fields(const uint8_t *d, uint32_t off, uint32_t size)
{
    uint32_t pos = 0u;
    int32_t f;
    uint8_t fsize;
    int32_t v;

    while (pos < size) {
        f = field_at(off + pos);
        if (f < 0) {
            return ERR_ACCESS_DENIED; /* the download starts inside a field */
        }
        if (f == (int32_t)XCP_N_FIELDS) {
            if (d[2u + pos] != 0u) {
                return ERR_OUT_OF_RANGE;
            }
            pos++;
        } else {
            fsize = FIELDS[f].size;
            if ((pos + fsize) > size) {
                return ERR_ACCESS_DENIED; /* the download ends inside the field */
            }
            v = (int32_t)le_get(d, 2u + pos, fsize); /* at most 2 bytes: < 2**16 */
            if (FIELDS[f].is_signed != 0u) {
                v = as_s16((uint32_t)v);
            }
            if ((v < FIELDS[f].lo) || (v > FIELDS[f].hi)) {
                return ERR_OUT_OF_RANGE;
            }
            pos += fsize;
        }
    }
    return OK;
}

/* The working page's byte at offset k once d's n_fields bytes are at off. */
static uint8_t page_after(const xcp_t *x, const uint8_t *d, uint32_t off, uint32_t n_fields,
                          uint32_t k)
{
    if ((k >= off) && (k < (off + n_fields))) {
        return d[(2u + k) - off];
    }
    return x->cal_work[k];
}

/* 1 if the page after the write may run: in each link one surface shift is 0. */
static uint8_t set_valid_after(const xcp_t *x, const uint8_t *d, uint32_t off, uint32_t n_fields)
{
    uint8_t lshift2;

    if ((page_after(x, d, off, n_fields, 10u) != 0u) &&
        (page_after(x, d, off, n_fields, 11u) != 0u)) {
        return 0u; /* link 1: zeta_lshift and zeta_rshift both set */
    }
    lshift2 = page_after(x, d, off, n_fields, XCP_LINK_SIZE + 10u);
    if ((lshift2 != 0u) && (page_after(x, d, off, n_fields, XCP_LINK_SIZE + 11u) != 0u)) {
        return 0u; /* link 2 */
    }
    return 1u;
}

static uint16_t cal_write(xcp_t *x, const uint8_t *d, uint32_t off, uint8_t size);

static uint16_t cmd_download(xcp_t *x, const uint8_t *d, uint8_t n)
{
    uint8_t size;
    uint8_t area;
    uint16_t r;

    if (n < 2u) {
        return ERR_CMD_SYNTAX;
    }
    size = d[1];
    if ((size < 1u) || (size > (XCP_MAX_CTO - 2u))) {
        return ERR_OUT_OF_RANGE;
    }
    if (n < (2u + size)) {
        return ERR_CMD_SYNTAX;
    }
    if ((x->locked & XCP_RESOURCE_CAL_PAG) != 0u) {
        return ERR_ACCESS_LOCKED;
    }
    area = mem_area(x->mta, size);
    if (area == AREA_NONE) {
        return ERR_ACCESS_DENIED;
    }
    if ((area != AREA_CAL) || (x->xcp_page != 0u)) {
        return ERR_WRITE_PROTECTED; /* measurements, ID strings, the reference page */
    }
    r = cal_write(x, d, x->mta - XCP_CAL_BASE, size);
    if (r == OK) {
        x->mta = x->mta + size;
    }
    return r;
}

/* DOWNLOAD's write at page offset off: whole fields, then maybe the commit byte; all checks
 * run on the page as it would be, before the first store. */
static uint16_t cal_write(xcp_t *x, const uint8_t *d, uint32_t off, uint8_t size)
{
    uint32_t n_fields = size;
    uint8_t commit = 0u;
    uint16_t r;
    uint8_t value;
    uint32_t i = 0u;

    if ((off + size) == XCP_CAL_SIZE) { /* the download ends with the commit byte */
        n_fields = (uint32_t)size - 1u;
        commit = 1u;
    }
    if ((n_fields > 0u) && (x->cal_work[COMMIT_OFF] == XCP_COMMIT_REQUEST)) {
        return ERR_CMD_BUSY; /* a committed set waits for the tick: no changes under it */
    }
    r = check_fields(d, off, n_fields);
    if (r != OK) {
        return r;
    }
    value = (commit != 0u) ? d[2u + n_fields] : XCP_COMMIT_IDLE;
    if ((value != XCP_COMMIT_IDLE) && (value != XCP_COMMIT_REQUEST)) {
        return ERR_OUT_OF_RANGE;
    }
    if ((value == XCP_COMMIT_REQUEST) && (set_valid_after(x, d, off, n_fields) == 0u)) {
        return ERR_OUT_OF_RANGE;
    }
    while (i < n_fields) {
        x->cal_work[off + i] = d[2u + i];
        i++;
    }
    if (commit != 0u) {
        x->cal_work[COMMIT_OFF] = value; /* REQUEST: taken at the next tick; IDLE: cancel */
    }
    return OK;
}

static uint16_t cmd_set_cal_page(xcp_t *x, const uint8_t *d, uint8_t n)
{
    uint8_t mode;

    if (n < 4u) {
        return ERR_CMD_SYNTAX;
    }
    if ((x->locked & XCP_RESOURCE_CAL_PAG) != 0u) {
        return ERR_ACCESS_LOCKED;
    }
    mode = d[1];
    if (((mode & (uint8_t)~(PAGE_ECU | PAGE_XCP | PAGE_ALL)) != 0u) || ((mode & 0x03u) == 0u)) {
        return ERR_MODE_NOT_VALID;
    }
    if (((mode & PAGE_ALL) == 0u) && (d[2] != 0u)) {
        return ERR_SEGMENT_NOT_VALID;
    }
    if (d[3] >= N_PAGES) {
        return ERR_PAGE_NOT_VALID;
    }
    if (((mode & PAGE_ECU) != 0u) && (d[3] != 0u)) {
        return ERR_PAGE_NOT_VALID; /* the controller runs the working page only */
    }
    if ((mode & PAGE_XCP) != 0u) {
        x->xcp_page = d[3];
    }
    return OK;
}

static uint16_t cmd_get_cal_page(xcp_t *x, const uint8_t *d, uint8_t n)
{
    if (n < 3u) {
        return ERR_CMD_SYNTAX;
    }
    if ((x->locked & XCP_RESOURCE_CAL_PAG) != 0u) {
        return ERR_ACCESS_LOCKED;
    }
    if ((d[1] != PAGE_ECU) && (d[1] != PAGE_XCP)) {
        return ERR_MODE_NOT_VALID;
    }
    if (d[2] != 0u) {
        return ERR_SEGMENT_NOT_VALID;
    }
    x->res[3] = (d[1] == PAGE_XCP) ? x->xcp_page : 0u;
    return OK;
}

static uint16_t cmd_free_daq(xcp_t *x)
{
    daq_free(x);
    return OK;
}

static uint16_t cmd_alloc_daq(xcp_t *x, const uint8_t *d, uint8_t n)
{
    uint32_t count;

    if (n < 4u) {
        return ERR_CMD_SYNTAX;
    }
    if (x->alloc != ALLOC_FREE) {
        return ERR_SEQUENCE;
    }
    count = le_get(d, 2u, 2u);
    if (count > XCP_MAX_DAQ) {
        return ERR_MEMORY_OVERFLOW;
    }
    x->n_daq = (uint8_t)count;
    x->alloc = ALLOC_DAQ;
    return OK;
}

static uint16_t cmd_alloc_odt(xcp_t *x, const uint8_t *d, uint8_t n)
{
    uint32_t daq;

    if (n < 5u) {
        return ERR_CMD_SYNTAX;
    }
    if ((x->alloc != ALLOC_DAQ) && (x->alloc != ALLOC_ODT)) {
        return ERR_SEQUENCE;
    }
    daq = le_get(d, 2u, 2u);
    if (daq >= x->n_daq) {
        return ERR_OUT_OF_RANGE;
    }
    if (x->daq_odt_count[daq] != 0u) {
        return ERR_SEQUENCE; /* a list's ODTs are allocated once */
    }
    if (d[4] > (uint32_t)(x->max_dto - x->n_odt)) {
        return ERR_MEMORY_OVERFLOW; /* more DTOs a tick than the slave may send */
    }
    x->daq_first_odt[daq] = x->n_odt;
    x->daq_odt_count[daq] = d[4];
    x->n_odt = (uint8_t)(x->n_odt + d[4]);
    x->alloc = ALLOC_ODT;
    return OK;
}

static uint16_t cmd_alloc_odt_entry(xcp_t *x, const uint8_t *d, uint8_t n)
{
    uint32_t daq;
    uint32_t odt;

    if (n < 6u) {
        return ERR_CMD_SYNTAX;
    }
    if ((x->alloc != ALLOC_ODT) && (x->alloc != ALLOC_ENTRY)) {
        return ERR_SEQUENCE;
    }
    daq = le_get(d, 2u, 2u);
    if ((daq >= x->n_daq) || (d[4] >= x->daq_odt_count[daq])) {
        return ERR_OUT_OF_RANGE;
    }
    odt = (uint32_t)x->daq_first_odt[daq] + d[4];
    if (x->odt_entry_count[odt] != 0u) {
        return ERR_SEQUENCE; /* an ODT's entries are allocated once */
    }
    if (d[5] > XCP_MAX_ODT_ENTRY_SIZE) {
        return ERR_OUT_OF_RANGE; /* an entry is >= 1 byte and a DTO carries 7 */
    }
    if (d[5] > (XCP_MAX_ODT_ENTRIES - x->n_entry)) {
        return ERR_MEMORY_OVERFLOW;
    }
    x->odt_first_entry[odt] = x->n_entry;
    x->odt_entry_count[odt] = d[5];
    x->n_entry = (uint8_t)(x->n_entry + d[5]);
    x->alloc = ALLOC_ENTRY;
    return OK;
}

static uint16_t cmd_set_daq_ptr(xcp_t *x, const uint8_t *d, uint8_t n)
{
    uint32_t daq;

    if (n < 6u) {
        return ERR_CMD_SYNTAX;
    }
    if (x->alloc != ALLOC_ENTRY) {
        return ERR_SEQUENCE;
    }
    daq = le_get(d, 2u, 2u);
    if ((daq >= x->n_daq) || (d[4] >= x->daq_odt_count[daq])) {
        return ERR_OUT_OF_RANGE;
    }
    if (d[5] >= x->odt_entry_count[x->daq_first_odt[daq] + d[4]]) {
        return ERR_OUT_OF_RANGE;
    }
    if (x->daq_running[daq] != 0u) {
        return ERR_DAQ_ACTIVE;
    }
    x->ptr_daq = (uint8_t)daq;
    x->ptr_odt = d[4];
    x->ptr_entry = d[5];
    x->ptr_valid = 1u;
    return OK;
}

/* Bytes of an ODT's written entries. */
static uint32_t odt_bytes(const xcp_t *x, uint32_t odt)
{
    uint32_t total = 0u;
    uint32_t i = 0u;

    while (i < x->odt_entry_count[odt]) {
        total += x->entry_size[x->odt_first_entry[odt] + i];
        i++;
    }
    return total;
}

static uint16_t cmd_write_daq(xcp_t *x, const uint8_t *d, uint8_t n)
{
    uint32_t addr;
    uint32_t odt;
    uint32_t e;

    if (n < 8u) {
        return ERR_CMD_SYNTAX;
    }
    if (x->ptr_valid == 0u) {
        return ERR_SEQUENCE;
    }
    if ((d[1] != 0xFFu) || (d[2] < 1u) || (d[2] > XCP_MAX_ODT_ENTRY_SIZE) || (d[3] != 0u)) {
        return ERR_OUT_OF_RANGE; /* no bit entries, 1..7 bytes, address extension 0 */
    }
    addr = le_get(d, 4u, 4u);
    if (mem_area(addr, d[2]) == AREA_NONE) {
        return ERR_ACCESS_DENIED;
    }
    odt = (uint32_t)x->daq_first_odt[x->ptr_daq] + x->ptr_odt;
    e = (uint32_t)x->odt_first_entry[odt] + x->ptr_entry;
    if (((odt_bytes(x, odt) - x->entry_size[e]) + d[2]) > ODT_BYTES_PID_OFF) {
        return ERR_DAQ_CONFIG; /* the ODT would not fit one DTO (START checks its mode's room) */
    }
    x->entry_addr[e] = addr;
    x->entry_size[e] = d[2];
    x->ptr_entry = (uint8_t)(x->ptr_entry + 1u);
    if (x->ptr_entry >= x->odt_entry_count[odt]) {
        x->ptr_valid = 0u; /* past the ODT's last entry: SET_DAQ_PTR again */
    }
    return OK;
}

static uint16_t cmd_set_daq_list_mode(xcp_t *x, const uint8_t *d, uint8_t n)
{
    uint32_t daq;

    if (n < 8u) {
        return ERR_CMD_SYNTAX;
    }
    daq = le_get(d, 2u, 2u);
    if (daq >= x->n_daq) {
        return ERR_OUT_OF_RANGE;
    }
    if ((le_get(d, 4u, 2u) != 0u) || (d[6] != 1u)) {
        return ERR_OUT_OF_RANGE; /* event channel 0, prescaler 1 */
    }
    if ((d[1] & (uint8_t)~MODE_PID_OFF) != 0u) {
        return ERR_MODE_NOT_VALID; /* no alternating, STIM, DTO counter or timestamp */
    }
    if (x->daq_running[daq] != 0u) {
        return ERR_DAQ_ACTIVE;
    }
    x->daq_mode[daq] = d[1];
    return OK;
}

/* 1 if a list can run: ODTs (one with PID_OFF), every entry written, each fits its DTO. */
static uint8_t daq_valid(const xcp_t *x, uint32_t daq)
{
    uint32_t j = 0u;
    uint32_t odt;
    uint32_t i;

    if (x->daq_odt_count[daq] == 0u) {
        return 0u;
    }
    if (((x->daq_mode[daq] & MODE_PID_OFF) != 0u) && (x->daq_odt_count[daq] != 1u)) {
        return 0u; /* without PIDs one ODT a list: its CAN ID names it */
    }
    while (j < x->daq_odt_count[daq]) {
        odt = (uint32_t)x->daq_first_odt[daq] + j;
        if (x->odt_entry_count[odt] == 0u) {
            return 0u;
        }
        i = 0u;
        while (i < x->odt_entry_count[odt]) {
            if (x->entry_size[x->odt_first_entry[odt] + i] == 0u) {
                return 0u;
            }
            i++;
        }
        if (((x->daq_mode[daq] & MODE_PID_OFF) == 0u) && (odt_bytes(x, odt) > ODT_BYTES)) {
            return 0u;
        }
        j++;
    }
    return 1u;
}

static uint16_t cmd_start_stop_daq_list(xcp_t *x, const uint8_t *d, uint8_t n)
{
    uint32_t daq;

    if (n < 4u) {
        return ERR_CMD_SYNTAX;
    }
    daq = le_get(d, 2u, 2u);
    if (d[1] > 2u) {
        return ERR_MODE_NOT_VALID;
    }
    if (daq >= x->n_daq) {
        return ERR_OUT_OF_RANGE;
    }
    if ((d[1] != 0u) && (daq_valid(x, daq) == 0u)) {
        return ERR_DAQ_CONFIG;
    }
    if (d[1] == 0u) {
        x->daq_running[daq] = 0u;
        x->daq_selected[daq] = 0u;
    } else if (d[1] == 1u) {
        x->daq_running[daq] = 1u;
    } else {
        x->daq_selected[daq] = 1u;
    }
    x->res[1] = x->daq_first_odt[daq]; /* FIRST_PID */
    return OK;
}

static uint16_t cmd_start_stop_synch(xcp_t *x, const uint8_t *d, uint8_t n)
{
    uint32_t i = 0u;

    if (n < 2u) {
        return ERR_CMD_SYNTAX;
    }
    if (d[1] > 2u) {
        return ERR_MODE_NOT_VALID;
    }
    while (i < XCP_MAX_DAQ) {
        if (d[1] == 0u) {
            x->daq_running[i] = 0u;
        } else if (x->daq_selected[i] != 0u) {
            x->daq_running[i] = (d[1] == 1u) ? 1u : 0u;
        } else {
            /* neither stopping all nor selected: unchanged */
        }
        x->daq_selected[i] = 0u;
        i++;
    }
    return OK;
}

static uint16_t cmd_get_daq_clock(xcp_t *x)
{
    le_put(x->res, 4u, x->clock, 4u);
    return OK;
}

static uint16_t cmd_get_daq_processor_info(xcp_t *x)
{
    x->res[1] = DAQ_PROPERTIES;
    le_put(x->res, 2u, XCP_MAX_DAQ, 2u);
    le_put(x->res, 4u, 1u, 2u); /* one event channel */
    x->res[6] = 0u;             /* MIN_DAQ: no predefined lists */
    x->res[7] = DAQ_KEY_BYTE;
    return OK;
}

static uint16_t cmd_get_daq_resolution_info(xcp_t *x)
{
    x->res[1] = 1u; /* granularity of a DAQ entry: byte */
    x->res[2] = XCP_MAX_ODT_ENTRY_SIZE;
    x->res[3] = 1u; /* STIM: byte granularity, size 0 (no STIM) */
    x->res[5] = TIMESTAMP_MODE; /* timestamp ticks 0 */
    return OK;
}

static uint16_t cmd_get_daq_event_info(xcp_t *x, const uint8_t *d, uint8_t n)
{
    if (n < 4u) {
        return ERR_CMD_SYNTAX;
    }
    if (le_get(d, 2u, 2u) != 0u) {
        return ERR_OUT_OF_RANGE;
    }
    x->res[1] = EVENT_PROPERTIES;
    x->res[2] = XCP_MAX_DAQ;
    x->res[3] = XCP_EVENT_NAME_LENGTH;
    x->res[4] = EVENT_CYCLE;
    x->res[5] = EVENT_UNIT;
    x->res[6] = EVENT_PRIORITY;
    x->mta = XCP_ID_BASE + XCP_EVENT_NAME_OFFSET; /* the master UPLOADs the name */
    return OK;
}

/* TRANSPORT_LAYER_CMD: GET_SLAVE_ID and GET_DAQ_ID of XCP on CAN (xcp-info asks both). */
static uint16_t cmd_transport_layer(xcp_t *x, const uint8_t *d, uint8_t n)
{
    if (n < 2u) {
        return ERR_CMD_SYNTAX;
    }
    if (d[1] == TL_GET_SLAVE_ID) {
        if (n < 6u) {
            return ERR_CMD_SYNTAX;
        }
        if ((d[2] != 0x58u) || (d[3] != 0x43u) || (d[4] != 0x50u) || (d[5] > 1u)) {
            return ERR_OUT_OF_RANGE; /* "XCP", mode 0 (echo) or 1 (inverse echo) */
        }
        x->res[1] = (d[5] == 0u) ? 0x58u : 0xA7u;
        x->res[2] = (d[5] == 0u) ? 0x43u : 0xBCu;
        x->res[3] = (d[5] == 0u) ? 0x50u : 0xAFu;
        le_put(x->res, 4u, XCP_CMD_ID, 4u);
        return OK;
    }
    if (d[1] == TL_GET_DAQ_ID) {
        if (n < 4u) {
            return ERR_CMD_SYNTAX;
        }
        if (le_get(d, 2u, 2u) >= XCP_MAX_DAQ) {
            return ERR_OUT_OF_RANGE; /* past the DBC's lists: xcp-info's loop ends here */
        }
        x->res[1] = 1u; /* the ID is fixed */
        le_put(x->res, 4u, XCP_DAQ_ID0 + le_get(d, 2u, 2u), 4u);
        return OK;
    }
    return ERR_CMD_UNKNOWN;
}

/* 1 for the DAQ list commands the DAQ resource locks. */
static uint8_t is_daq_cmd(uint8_t cmd)
{
    if ((cmd == CMD_FREE_DAQ) || (cmd == CMD_ALLOC_DAQ) || (cmd == CMD_ALLOC_ODT)) {
        return 1u;
    }
    if ((cmd == CMD_ALLOC_ODT_ENTRY) || (cmd == CMD_SET_DAQ_PTR) || (cmd == CMD_WRITE_DAQ)) {
        return 1u;
    }
    if ((cmd == CMD_SET_DAQ_LIST_MODE) || (cmd == CMD_START_STOP_DAQ_LIST)) {
        return 1u;
    }
    if (cmd == CMD_START_STOP_SYNCH) {
        return 1u;
    }
    return 0u;
}

static uint16_t dispatch_daq(xcp_t *x, const uint8_t *d, uint8_t n)
{
    uint16_t r;

    if ((x->locked & XCP_RESOURCE_DAQ) != 0u) {
        return ERR_ACCESS_LOCKED;
    }
    switch (d[0]) {
    case CMD_FREE_DAQ:
        r = cmd_free_daq(x);
        break;
    case CMD_ALLOC_DAQ:
        r = cmd_alloc_daq(x, d, n);
        break;
    case CMD_ALLOC_ODT:
        r = cmd_alloc_odt(x, d, n);
        break;
    case CMD_ALLOC_ODT_ENTRY:
        r = cmd_alloc_odt_entry(x, d, n);
        break;
    case CMD_SET_DAQ_PTR:
        r = cmd_set_daq_ptr(x, d, n);
        break;
    case CMD_WRITE_DAQ:
        r = cmd_write_daq(x, d, n);
        break;
    case CMD_SET_DAQ_LIST_MODE:
        r = cmd_set_daq_list_mode(x, d, n);
        break;
    case CMD_START_STOP_DAQ_LIST:
        r = cmd_start_stop_daq_list(x, d, n);
        break;
    case CMD_START_STOP_SYNCH:
        r = cmd_start_stop_synch(x, d, n);
        break;
    default:
        r = ERR_CMD_UNKNOWN;
        break;
    }
    return r;
}

static uint16_t dispatch(xcp_t *x, const uint8_t *d, uint8_t n)
{
    uint16_t r;

    switch (d[0]) {
    case CMD_CONNECT:
        r = cmd_connect(x, n);
        break;
    case CMD_DISCONNECT:
        session_end(x);
        r = OK;
        break;
    case CMD_GET_STATUS:
        r = cmd_get_status(x);
        break;
    case CMD_SYNCH:
        r = ERR_CMD_SYNCH;
        break;
    case CMD_GET_COMM_MODE_INFO:
        r = cmd_get_comm_mode_info(x);
        break;
    case CMD_GET_ID:
        r = cmd_get_id(x, d, n);
        break;
    case CMD_GET_SEED:
        r = cmd_get_seed(x, d, n);
        break;
    case CMD_UNLOCK:
        r = cmd_unlock(x, d, n);
        break;
    case CMD_SET_MTA:
        r = cmd_set_mta(x, d, n);
        break;
    case CMD_UPLOAD:
        r = cmd_upload(x, d, n);
        break;
    case CMD_SHORT_UPLOAD:
        r = cmd_short_upload(x, d, n);
        break;
    case CMD_BUILD_CHECKSUM:
        r = cmd_build_checksum(x, d, n);
        break;
    case CMD_DOWNLOAD:
        r = cmd_download(x, d, n);
        break;
    case CMD_SET_CAL_PAGE:
        r = cmd_set_cal_page(x, d, n);
        break;
    case CMD_GET_CAL_PAGE:
        r = cmd_get_cal_page(x, d, n);
        break;
    case CMD_GET_DAQ_CLOCK:
        r = cmd_get_daq_clock(x);
        break;
    case CMD_GET_DAQ_PROCESSOR_INFO:
        r = cmd_get_daq_processor_info(x);
        break;
    case CMD_GET_DAQ_RESOLUTION_INFO:
        r = cmd_get_daq_resolution_info(x);
        break;
    case CMD_GET_DAQ_EVENT_INFO:
        r = cmd_get_daq_event_info(x, d, n);
        break;
    case CMD_TRANSPORT_LAYER:
        r = cmd_transport_layer(x, d, n);
        break;
    default:
        r = (is_daq_cmd(d[0]) != 0u) ? dispatch_daq(x, d, n) : ERR_CMD_UNKNOWN;
        break;
    }
    return r;
}

uint8_t xcp_on_cto(xcp_t *x, const uint8_t *data, uint8_t len)
{
    uint16_t r;

    x->res_len = 0u;
    if ((len < 1u) || (len > XCP_MAX_CTO)) {
        return 0u; /* not a CTO: classic CAN carries 1..8 bytes */
    }
    if ((x->connected == 0u) && (data[0] != CMD_CONNECT)) {
        return 0u; /* DISCONNECTED: only CONNECT is answered */
    }
    res_clear(x);
    r = dispatch(x, data, len);
    if (r != OK) {
        res_clear(x);
        x->res[0] = PID_ERR;
        x->res[1] = (uint8_t)r;
    }
    return x->res_len;
}

uint8_t xcp_take(xcp_t *x, smc_q15_t *smc)
{
    if (x->cal_work[COMMIT_OFF] != XCP_COMMIT_REQUEST) {
        return 0u;
    }
    cal_link_get(x->cal_work, 0u, &smc->link1);
    cal_link_get(x->cal_work, XCP_LINK_SIZE, &smc->link2);
    x->cal_work[COMMIT_OFF] = XCP_COMMIT_IDLE;
    copy_page(x->cal_run, x->cal_work);
    x->cal_commits = x->cal_commits + 1u;
    return 1u;
}

void xcp_meas_put(xcp_t *x, uint32_t address, uint32_t value, uint8_t size)
{
    le_put(x->meas, address - XCP_MEAS_BASE, value, size);
}

uint32_t xcp_event(xcp_t *x, xcp_frame_t dtos[XCP_MAX_DTO_PER_TICK])
{
    uint32_t n = 0u;
    uint32_t daq = 0u;
    uint32_t j;
    uint32_t odt;
    uint32_t pos;
    uint32_t i;
    uint32_t e;
    uint32_t k;
    xcp_frame_t *dto;

    x->clock = x->clock + 1u;
    while (daq < XCP_MAX_DAQ) {
        if (x->daq_running[daq] != 0u) {
            j = 0u;
            while (j < x->daq_odt_count[daq]) {
                odt = (uint32_t)x->daq_first_odt[daq] + j;
                dto = &dtos[n];
                dto->id = XCP_DAQ_ID0 + daq;
                dto->len = XCP_MAX_CTO;
                for (k = 0u; k < XCP_MAX_CTO; k++) {
                    dto->data[k] = 0u;
                }
                pos = 0u;
                if ((x->daq_mode[daq] & MODE_PID_OFF) == 0u) {
                    dto->data[0] = (uint8_t)odt; /* PID: the ODT's absolute number */
                    pos = 1u;
                }
                i = 0u;
                while (i < x->odt_entry_count[odt]) {
                    e = (uint32_t)x->odt_first_entry[odt] + i;
                    mem_read(x, mem_area(x->entry_addr[e], x->entry_size[e]), x->entry_addr[e],
                             dto->data, pos, x->entry_size[e]);
                    pos += x->entry_size[e];
                    i++;
                }
                n++;
                j++;
            }
        }
        daq++;
    }
    return n;
}
