/**
 * @file mt19937.h
 * @brief CPython's random.Random in C: MT19937, its seeding by an int, and the draws the
 *        fault model makes (random, getrandbits, randrange, uniform, randbytes).
 *
 * Bit-exact with CPython 3.11's Modules/_randommodule.c (the generator, init_by_array,
 * random(), getrandbits()) and Lib/random.py (_randbelow_with_getrandbits, uniform,
 * randbytes), so rig/hil/fault_model.py's draws and fault_lane.c's are the same numbers
 * (tests/rig/offline/test_c_fault_lane.py compares them on random seeds).
 *
 * Seeding: random.Random(seed) for an int seed takes abs(seed), splits it into 32-bit
 * words from the least significant (one word, 0, for seed 0) and calls init_by_array on
 * them. mt19937_seed_by_array takes those words (rig.offline.c_fault_lane.seed_words
 * makes them from a Python int of any size); mt19937_seed_u64 splits a 64-bit seed
 * itself (rig.hil.fault_model.stream_seed's seeds are 64-bit).
 *
 * The state is a plain struct (no allocation): a caller holds as many as it needs.
 */
#ifndef MT19937_H
#define MT19937_H

#include <stddef.h>
#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

#define MT19937_N 624u /**< state words */

/** One generator: random.Random's state (getstate()'s 624 words and its index). */
typedef struct {
    uint32_t state[MT19937_N]; /**< the twister's words */
    uint32_t index;            /**< next word to temper; MT19937_N: regenerate first */
} mt19937_t;

/**
 * @brief random.Random(seed) from the seed's 32-bit words (CPython's init_by_array).
 * @param[out] mt          the generator
 * @param[in]  key         abs(seed) as 32-bit words, least significant first; no zero
 *                         words above the most significant non-zero one (CPython uses
 *                         (bit_length - 1) // 32 + 1 words, one for seed 0)
 * @param[in]  key_length  words in key, >= 1
 */
void mt19937_seed_by_array(mt19937_t *mt, const uint32_t key[], size_t key_length);

/**
 * @brief random.Random(seed) for 0 <= seed < 2**64: one word below 2**32, else two.
 * @param[out] mt    the generator
 * @param[in]  seed  the seed (rig.hil.fault_model.stream_seed's are 64-bit)
 */
void mt19937_seed_u64(mt19937_t *mt, uint64_t seed);

/**
 * @brief The next tempered 32-bit word (CPython's genrand_uint32).
 * @param[in,out] mt  the generator
 * @return 0 .. 2**32 - 1
 */
uint32_t mt19937_genrand_uint32(mt19937_t *mt);

/**
 * @brief random(): (a * 2**26 + b) / 2**53, a = word >> 5, b = next word >> 6.
 * @param[in,out] mt  the generator (two words drawn)
 * @return a double in [0, 1), a multiple of 2**-53
 */
double mt19937_random(mt19937_t *mt);

/**
 * @brief getrandbits(k) for 0 <= k <= 64 (k = 0: 0, nothing drawn, as CPython 3.11).
 *
 * k <= 32: one word >> (32 - k). k > 32: words least significant first, the last one
 * shifted right by (32 - k % 32) when k is not a multiple of 32 (CPython's loop).
 * @param[in,out] mt  the generator
 * @param[in]     k   bits, 0..64
 * @return 0 .. 2**k - 1
 */
uint64_t mt19937_getrandbits(mt19937_t *mt, uint32_t k);

/**
 * @brief randrange(n) for n >= 1 (_randbelow_with_getrandbits: getrandbits(n.bit_length())
 *        until it is below n).
 * @param[in,out] mt  the generator
 * @param[in]     n   the bound, >= 1 (0 returns 0 and draws nothing; Python would raise)
 * @return 0 .. n - 1
 */
uint64_t mt19937_randbelow(mt19937_t *mt, uint64_t n);

/**
 * @brief uniform(a, b): a + (b - a) * random(), as Lib/random.py writes it.
 * @param[in,out] mt  the generator (one random())
 * @param[in]     a   low end
 * @param[in]     b   high end
 * @return a + (b - a) * random(), rounded as Python rounds it (build with -ffp-contract=off)
 */
double mt19937_uniform(mt19937_t *mt, double a, double b);

/**
 * @brief randbytes(n): getrandbits(8 * n).to_bytes(n, "little").
 * @param[in,out] mt   the generator (ceil(n / 4) words)
 * @param[out]    out  n bytes
 * @param[in]     n    bytes wanted
 */
void mt19937_randbytes(mt19937_t *mt, uint8_t out[], size_t n);

#ifdef __cplusplus
}
#endif

#endif /* MT19937_H */
