/*
 * Python's random.Random in C: the Mersenne Twister MT19937 with CPython's seeding
 * of an int seed, random() and normalvariate(), so that a native core draws the
 * same numbers bit for bit as its Python core with the same seed.
 */
#ifndef SERVO_COSIM_PYRANDOM_H
#define SERVO_COSIM_PYRANDOM_H

#include <stdint.h>

#define PYRANDOM_WORDS 624 /* words of the generator's state */

typedef struct {
    uint32_t words[PYRANDOM_WORDS];
    int index; /* next word to temper, 0..PYRANDOM_WORDS (getstate()'s last entry) */
} PyRandom;

/* random.Random(seed) for an int seed: init_by_array over the 32-bit words of |seed|. */
void pyrandom_seed(PyRandom *generator, unsigned long long seed);

/* random.Random.random(): a float in [0, 1) with 53 random bits. */
double pyrandom_random(PyRandom *generator);

/* random.Random.normalvariate(mu, sigma): Kinderman and Monahan's ratio of uniforms. */
double pyrandom_normalvariate(PyRandom *generator, double mu, double sigma);

#endif
