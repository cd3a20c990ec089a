#include "pyrandom.h"

#include <math.h>
#include <stddef.h>

#define N PYRANDOM_WORDS
#define M 397
#define MATRIX_A 0x9908b0dfU
#define UPPER_MASK 0x80000000U
#define LOWER_MASK 0x7fffffffU

static void init_genrand(PyRandom *generator, uint32_t s)
{
    uint32_t *mt = generator->words;
    mt[0] = s;
    for (int i = 1; i < N; i++)
        mt[i] = 1812433253U * (mt[i - 1] ^ (mt[i - 1] >> 30)) + (uint32_t)i;
    generator->index = N;
}

static void init_by_array(PyRandom *generator, const uint32_t *key, size_t length)
{
    uint32_t *mt = generator->words;
    init_genrand(generator, 19650218U);
    size_t i = 1, j = 0;
    for (size_t k = N > length ? N : length; k; k--) {
        mt[i] = (mt[i] ^ ((mt[i - 1] ^ (mt[i - 1] >> 30)) * 1664525U)) + key[j] + (uint32_t)j;
        i++;
        j++;
        if (i >= N) {
            mt[0] = mt[N - 1];
            i = 1;
        }
        if (j >= length)
            j = 0;
    }
    for (size_t k = N - 1; k; k--) {
        mt[i] = (mt[i] ^ ((mt[i - 1] ^ (mt[i - 1] >> 30)) * 1566083941U)) - (uint32_t)i;
        i++;
        if (i >= N) {
            mt[0] = mt[N - 1];
            i = 1;
        }
    }
    mt[0] = 0x80000000U; /* a non-zero initial array */
}

void pyrandom_seed(PyRandom *generator, unsigned long long seed)
{
    uint32_t key[2] = {(uint32_t)seed, (uint32_t)(seed >> 32)};
    init_by_array(generator, key, key[1] ? 2 : 1); /* as many words as |seed| needs, at least one */
}

static uint32_t genrand_uint32(PyRandom *generator)
{
    static const uint32_t mag01[2] = {0x0U, MATRIX_A};
    uint32_t *mt = generator->words;
    uint32_t y;
    if (generator->index >= N) { /* generate N words at one time */
        int kk;
        for (kk = 0; kk < N - M; kk++) {
            y = (mt[kk] & UPPER_MASK) | (mt[kk + 1] & LOWER_MASK);
            mt[kk] = mt[kk + M] ^ (y >> 1) ^ mag01[y & 0x1U];
        }
        for (; kk < N - 1; kk++) {
            y = (mt[kk] & UPPER_MASK) | (mt[kk + 1] & LOWER_MASK);
            mt[kk] = mt[kk + (M - N)] ^ (y >> 1) ^ mag01[y & 0x1U];
        }
        y = (mt[N - 1] & UPPER_MASK) | (mt[0] & LOWER_MASK);
        mt[N - 1] = mt[M - 1] ^ (y >> 1) ^ mag01[y & 0x1U];
        generator->index = 0;
    }
    y = mt[generator->index++];
    y ^= (y >> 11);
    y ^= (y << 7) & 0x9d2c5680U;
    y ^= (y << 15) & 0xefc60000U;
    y ^= (y >> 18);
    return y;
}

double pyrandom_random(PyRandom *generator)
{
    uint32_t a = genrand_uint32(generator) >> 5, b = genrand_uint32(generator) >> 6;
    return (a * 67108864.0 + b) * (1.0 / 9007199254740992.0);
}

double pyrandom_normalvariate(PyRandom *generator, double mu, double sigma)
{
    /* NV_MAGICCONST = 4 exp(-0.5) / sqrt(2), with the run-time exp() as Python has it
     * (volatile: a compile-time exp could round differently). */
    volatile double minus_half = -0.5;
    const double nv_magicconst = 4 * exp(minus_half) / sqrt(2.0);
    double z;
    for (;;) {
        double u1 = pyrandom_random(generator);
        double u2 = 1.0 - pyrandom_random(generator);
        z = nv_magicconst * (u1 - 0.5) / u2;
        double zz = z * z / 4.0;
        if (zz <= -log(u2))
            break;
    }
    return mu + z * sigma;
}
