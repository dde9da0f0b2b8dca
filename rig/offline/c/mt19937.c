/**
 * @file mt19937.c
 * @brief CPython's random.Random: MT19937 (Matsumoto and Nishimura's 2002 reference, as
 *        CPython's Modules/_randommodule.c carries it) and Lib/random.py's draws on top.
 */
#include "mt19937.h"

#define MT19937_M 397u
#define MATRIX_A 0x9908b0dfU   /* constant vector a */
#define UPPER_MASK 0x80000000U /* most significant w-r bits */
#define LOWER_MASK 0x7fffffffU /* least significant r bits */

/* init_genrand: the state from one word. */
static void init_genrand(mt19937_t *mt, uint32_t s)
{
    uint32_t mti;
    mt->state[0] = s;
    for (mti = 1u; mti < MT19937_N; mti++) {
        /* mt[i] = 1812433253 * (mt[i-1] ^ (mt[i-1] >> 30)) + i, mod 2**32 */
        mt->state[mti] = 1812433253U * (mt->state[mti - 1u] ^ (mt->state[mti - 1u] >> 30)) + mti;
    }
    mt->index = mti;
}

void mt19937_seed_by_array(mt19937_t *mt, const uint32_t key[], size_t key_length)
{
    uint32_t *s = mt->state;
    size_t i = 1u;
    size_t j = 0u;
    size_t k;
    init_genrand(mt, 19650218U);
    k = (MT19937_N > key_length) ? MT19937_N : key_length;
    for (; k != 0u; k--) {
        /* non linear: mt[i] = (mt[i] ^ ((mt[i-1] ^ (mt[i-1] >> 30)) * 1664525)) + key[j] + j */
        s[i] = (s[i] ^ ((s[i - 1u] ^ (s[i - 1u] >> 30)) * 1664525U)) + key[j] + (uint32_t)j;
        i++;
        j++;
        if (i >= MT19937_N) {
            s[0] = s[MT19937_N - 1u];
            i = 1u;
        }
        if (j >= key_length) {
            j = 0u;
        }
    }
    for (k = MT19937_N - 1u; k != 0u; k--) {
        /* non linear: mt[i] = (mt[i] ^ ((mt[i-1] ^ (mt[i-1] >> 30)) * 1566083941)) - i */
        s[i] = (s[i] ^ ((s[i - 1u] ^ (s[i - 1u] >> 30)) * 1566083941U)) - (uint32_t)i;
        i++;
        if (i >= MT19937_N) {
            s[0] = s[MT19937_N - 1u];
            i = 1u;
        }
    }
    s[0] = 0x80000000U; /* MSB is 1; assuring non-zero initial array */
}

void mt19937_seed_u64(mt19937_t *mt, uint64_t seed)
{
    /* CPython: (bit_length - 1) // 32 + 1 words, least significant first; one for 0 */
    uint32_t key[2];
    key[0] = (uint32_t)(seed & 0xffffffffU);
    key[1] = (uint32_t)(seed >> 32);
    mt19937_seed_by_array(mt, key, (key[1] != 0u) ? 2u : 1u);
}

/* Generate N words at one time (genrand_uint32's refill). */
static void mt19937_twist(mt19937_t *mt)
{
    static const uint32_t mag01[2] = {0x0U, MATRIX_A}; /* mag01[x] = x * MATRIX_A */
    uint32_t *s = mt->state;
    uint32_t y;
    uint32_t kk;
    for (kk = 0u; kk < MT19937_N - MT19937_M; kk++) {
        y = (s[kk] & UPPER_MASK) | (s[kk + 1u] & LOWER_MASK);
        s[kk] = s[kk + MT19937_M] ^ (y >> 1) ^ mag01[y & 0x1U];
    }
    for (; kk < MT19937_N - 1u; kk++) {
        y = (s[kk] & UPPER_MASK) | (s[kk + 1u] & LOWER_MASK);
        s[kk] = s[kk + MT19937_M - MT19937_N] ^ (y >> 1) ^ mag01[y & 0x1U];
    }
    y = (s[MT19937_N - 1u] & UPPER_MASK) | (s[0] & LOWER_MASK);
    s[MT19937_N - 1u] = s[MT19937_M - 1u] ^ (y >> 1) ^ mag01[y & 0x1U];
    mt->index = 0u;
}

uint32_t mt19937_genrand_uint32(mt19937_t *mt)
{
    uint32_t y;
    if (mt->index >= MT19937_N) {
        mt19937_twist(mt);
    }
    y = mt->state[mt->index];
    mt->index++;
    y ^= (y >> 11);
    y ^= (y << 7) & 0x9d2c5680U;
    y ^= (y << 15) & 0xefc60000U;
    y ^= (y >> 18);
    return y;
}

double mt19937_random(mt19937_t *mt)
{
    /* a: 27 random bits, b: 26; (a * 2**26 + b) / 2**53, both operations exact */
    uint32_t a = mt19937_genrand_uint32(mt) >> 5;
    uint32_t b = mt19937_genrand_uint32(mt) >> 6;
    return ((double)a * 67108864.0 + (double)b) * (1.0 / 9007199254740992.0);
}

uint64_t mt19937_getrandbits(mt19937_t *mt, uint32_t k)
{
    uint64_t r = 0u;
    uint32_t shift = 0u;
    uint32_t left = k;
    if (k == 0u) {
        return 0u;
    }
    if (k <= 32u) { /* CPython's fast path */
        return (uint64_t)(mt19937_genrand_uint32(mt) >> (32u - k));
    }
    /* Fill by 32-bit words, least significant first; the last drops its low bits. */
    while (left > 0u) {
        uint32_t w = mt19937_genrand_uint32(mt);
        if (left < 32u) {
            w >>= (32u - left);
        }
        r |= (uint64_t)w << shift;
        shift += 32u;
        left = (left > 32u) ? left - 32u : 0u;
    }
    return r;
}

/* int.bit_length() */
static uint32_t bit_length(uint64_t n)
{
    uint32_t k = 0u;
    while (n != 0u) {
        k++;
        n >>= 1;
    }
    return k;
}

uint64_t mt19937_randbelow(mt19937_t *mt, uint64_t n)
{
    uint32_t k;
    uint64_t r;
    if (n == 0u) {
        return 0u;
    }
    k = bit_length(n); /* don't use (n-1) here because n can be 1 */
    r = mt19937_getrandbits(mt, k); /* 0 <= r < 2**k */
    while (r >= n) {
        r = mt19937_getrandbits(mt, k);
    }
    return r;
}

double mt19937_uniform(mt19937_t *mt, double a, double b)
{
    return a + (b - a) * mt19937_random(mt);
}

void mt19937_randbytes(mt19937_t *mt, uint8_t out[], size_t n)
{
    /* getrandbits(8n): word w covers bytes 4w..4w+3 (little-endian); a last partial word
       keeps its top bits, shifted down (CPython's r >>= 32 - k). */
    size_t i = 0u;
    while (i < n) {
        size_t left = n - i;
        uint32_t w = mt19937_genrand_uint32(mt);
        size_t b;
        if (left < 4u) {
            w >>= (32u - 8u * (uint32_t)left);
        }
        for (b = 0u; b < 4u && i < n; b++) {
            out[i] = (uint8_t)(w & 0xffU);
            w >>= 8;
            i++;
        }
    }
}
