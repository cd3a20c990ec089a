/*
 * The master's stepping loop in C: one call steps a chunk of communication
 * points (scenarios/engine/stepping.py compiles it with gcc and drives it;
 * scenarios/engine/master.py has the same loop in Python, which runs when
 * this library is missing, and both give bit-identical results).
 *
 * It does exactly what Master._step does in either ordering, on the
 * same memory: the master's value store (one double per exchanged or recorded
 * value), its value-reference arrays and the FMUs' own fmi2SetReal,
 * fmi2DoStep and fmi2GetReal, reached through the pointers ctypes resolved.
 * Per step k, t = times[k] and h = steps[k] (the master's communication
 * points and step sizes), then per component in declared order (Gauss-Seidel)
 * or gathers first, then the calls (Jacobi):
 *
 *   gather: in_values[j] = store[in_source[j]], then each delay line of the
 *           component swaps in the value of `length` steps earlier;
 *   fmi2SetReal(in_vr, n_in, in_values)   when n_in > 0
 *   fmi2DoStep(t, h, fmi2True)
 *   fmi2GetReal(out_vr, n, out_values)    n = n_all on recorded rows
 *                                         ((k + 1) % decimation == 0), else n_every
 *
 * and after the step the whole store is copied to snapshots[k - k0]. Every
 * status is checked: on Discard, Error or Fatal the loop stops and reports
 * the component, the function and the status; the steps before k are done.
 *
 * No Python API is used, so the loop runs with or without the GIL (the
 * Python side calls it through ctypes.PyDLL only when every FMU is a
 * pythonfmu one). It does no arithmetic on the values it moves.
 *
 * The same library writes the result CSVs' text (servo_csv_rows, at the end):
 * each double as Python's repr(float) writes it.
 */
#include <stddef.h>
#include <stdint.h>
#include <string.h>

/*
 * The tables of servo_csv_rows (SERVO_POW5, SERVO_POW5_INV, SERVO_POW10, SERVO_DIGIT_PAIRS) and
 * its integer logarithms (SERVO_LOG10_POW2, SERVO_LOG10_POW5, SERVO_POW5_BITS) come before this
 * file: stepping.py generates them from exact integers (repr_tables) when it compiles it.
 */

#define SERVO_STEPPING_ABI 3 /* scenarios/stepping.py checks it: change it with the structures */

typedef int (*values_fn)(void *instance, const unsigned int *vr, size_t n, double *values);
typedef int (*do_step_fn)(void *instance, double t, double h, int no_state_reset);

typedef struct {
    void *instance;
    do_step_fn do_step;
    values_fn set_real; /* fmi2SetReal takes const double *: same ABI */
    values_fn get_real;
    const unsigned int *in_vr;
    double *in_values;      /* the component's input slice of the store */
    const long *in_source;  /* store index of each input's source */
    size_t n_in;
    const unsigned int *out_vr;
    double *out_values;     /* the component's output slice of the store */
    size_t n_every;         /* outputs fetched at every step */
    size_t n_all;           /* outputs fetched on recorded rows (n_every first) */
} Component;

typedef struct {
    long component; /* the line follows this component's gather */
    long slot;      /* store index of the delayed input */
    double *ring;   /* the last `length` values the input received from its source */
    long length;    /* the delay, in steps (>= 1) */
    long next;      /* the ring's oldest value, replaced at the next step */
} DelayLine;

typedef struct {
    Component *components;
    long n_components;
    DelayLine *delays;
    long n_delays;
    double *store;
    size_t n_store;
    const double *times; /* t_k [s], one per communication point */
    const double *steps; /* the step of doStep k [s], one per step */
    long decimation;
    int jacobi;
} Loop;

typedef struct {
    long component;
    long function; /* 0 fmi2SetReal, 1 fmi2DoStep, 2 fmi2GetReal */
    long status;
} Failure;

int servo_stepping_abi(void)
{
    return SERVO_STEPPING_ABI;
}

static void gather(const Loop *loop, long i)
{
    const Component *c = &loop->components[i];
    double *store = loop->store;
    for (size_t j = 0; j < c->n_in; ++j)
        c->in_values[j] = store[c->in_source[j]];
    for (long d = 0; d < loop->n_delays; ++d) {
        DelayLine *line = &loop->delays[d];
        if (line->component != i)
            continue;
        double received = store[line->slot];
        store[line->slot] = line->ring[line->next];
        line->ring[line->next] = received;
        line->next = (line->next + 1) % line->length;
    }
}

/* The calls of component i at step k; 0, or the failing status (failure filled in). */
static int call(const Loop *loop, long i, double t, double h, int row, Failure *failure)
{
    const Component *c = &loop->components[i];
    int status;
    if (c->n_in) {
        status = c->set_real(c->instance, c->in_vr, c->n_in, c->in_values);
        if (status > 1) {
            failure->component = i, failure->function = 0, failure->status = status;
            return status;
        }
    }
    status = c->do_step(c->instance, t, h, 1);
    if (status > 1) {
        failure->component = i, failure->function = 1, failure->status = status;
        return status;
    }
    size_t n_out = row ? c->n_all : c->n_every;
    if (n_out) {
        status = c->get_real(c->instance, c->out_vr, n_out, c->out_values);
        if (status > 1) {
            failure->component = i, failure->function = 2, failure->status = status;
            return status;
        }
    }
    return 0;
}

/*
 * Steps k0 .. k1-1; returns k1, or the step k whose call failed (failure says which).
 * snapshots holds (k1 - k0) rows of n_store doubles.
 */
long servo_step(Loop *loop, long k0, long k1, double *snapshots, Failure *failure)
{
    for (long k = k0; k < k1; ++k) {
        double t = loop->times[k], h = loop->steps[k];
        int row = (k + 1) % loop->decimation == 0;
        if (loop->jacobi) {
            for (long i = 0; i < loop->n_components; ++i)
                gather(loop, i);
            for (long i = 0; i < loop->n_components; ++i)
                if (call(loop, i, t, h, row, failure))
                    return k;
        } else {
            for (long i = 0; i < loop->n_components; ++i) {
                gather(loop, i);
                if (call(loop, i, t, h, row, failure))
                    return k;
            }
        }
        memcpy(snapshots + (size_t)(k - k0) * loop->n_store, loop->store, loop->n_store * sizeof(double));
    }
    return k1;
}

/*
 * ---- The CSV text of doubles, each value as Python's repr(float) writes it ----
 *
 * repr gives the shortest decimal that reads back as the same double and, of
 * several such, the one nearest the double (ties to an even last digit).
 * Here that decimal is found the way Ryu does it (Ulf Adams, PLDI 2018): the
 * double v = m2 * 2^e2 has a rounding interval, the reals that read back as v
 * (halfway to each neighbour; its ends belong to it when m2 is even, as
 * round-to-even reads them). Scaled by 4, the interval's lower end, v and its
 * upper end are mm, mv and mp, integers. They are divided by a power of ten
 * 10^e10, chosen so the three quotients vm, vr, vp are below 2^64 and still
 * far enough apart, through one multiplication by a 128-bit power of five
 * (or its inverse) and a shift; the tables are exact to their 125 bits, enough
 * for the quotients to be exact floors. Then decimal digits are removed from
 * all three while vp and vm still differ in what remains: the shortest
 * decimal in the interval. Whether the removed digits of vm and vr were all
 * zero is followed exactly, for the interval's ends and for ties.
 */

typedef unsigned __int128 uint128;

/* floor(m * multiplier / 2^shift), multiplier = {low 64 bits, high 64 bits}, 64 <= shift < 192 */
static inline uint64_t multiply_shift(uint64_t m, const uint64_t multiplier[2], int32_t shift)
{
    uint128 low = (uint128)m * multiplier[0];
    uint128 high = (uint128)m * multiplier[1];
    return (uint64_t)((high + (low >> 64)) >> (shift - 64));
}

static inline int multiple_of_power_of_5(uint64_t value, uint32_t p)
{
    uint32_t count = 0;
    while (value % 5 == 0 && count < p) {
        value /= 5;
        ++count;
    }
    return count >= p;
}

static inline int multiple_of_power_of_2(uint64_t value, uint32_t p)
{
    return p < 64 && (value & ((UINT64_C(1) << p) - 1)) == 0;
}

/* The shortest nearest decimal of a finite nonzero double: *digits * 10^*exponent. */
static void shortest_decimal(uint64_t fraction, uint32_t biased_exponent, uint64_t *digits, int32_t *exponent)
{
    uint64_t m2;
    int32_t e2; /* v = mv * 2^e2 with mv = 4 m2: two more bits for the interval's ends */
    if (biased_exponent == 0) {
        m2 = fraction;
        e2 = 1 - 1075 - 2;
    } else {
        m2 = fraction | (UINT64_C(1) << 52);
        e2 = (int32_t)biased_exponent - 1075 - 2;
    }
    const int even = (m2 & 1) == 0; /* round-to-even reads the interval's ends as v */
    /* the lower end is half a step below v; a quarter step at a power of two (fraction 0), whose
     * lower neighbour is half as far, except at the smallest normal exponent (same step below) */
    const uint32_t lower_half = fraction != 0 || biased_exponent <= 1;
    const uint64_t mv = 4 * m2, mp = mv + 2, mm = mv - 1 - lower_half;

    uint64_t vr, vp, vm;
    int32_t e10;
    int vm_zeros = 0, vr_zeros = 0; /* the digits of vm, vr below 10^e10 are all zero */
    if (e2 >= 0) {
        /* divide by 10^q: multiply by 2^e2 / 5^q (the inverse table), one digit more than needed */
        const uint32_t q = SERVO_LOG10_POW2(e2) - (e2 > 3);
        const int32_t shift = -e2 + (int32_t)q + (int32_t)SERVO_POW5_BITS((int32_t)q) - 1 + SERVO_POW5_INV_WIDTH;
        e10 = (int32_t)q;
        vr = multiply_shift(mv, SERVO_POW5_INV[q], shift);
        vp = multiply_shift(mp, SERVO_POW5_INV[q], shift);
        vm = multiply_shift(mm, SERVO_POW5_INV[q], shift);
        /* exact quotients: 10^q divides x * 2^e2 iff 5^q divides x, possible only while 5^q < 2^55 */
        if (q <= 23) {
            vr_zeros = multiple_of_power_of_5(mv, q);
            if (even)
                vm_zeros = multiple_of_power_of_5(mm, q);
            else
                vp -= (uint64_t)multiple_of_power_of_5(mp, q); /* the excluded upper end itself */
        }
    } else {
        /* divide by 10^(q + e2): multiply by 5^(-e2 - q) and shift by q */
        const uint32_t q = SERVO_LOG10_POW5(-e2) - (-e2 > 1);
        const int32_t i = -e2 - (int32_t)q;
        const int32_t shift = (int32_t)q - ((int32_t)SERVO_POW5_BITS(i) - SERVO_POW5_WIDTH);
        e10 = (int32_t)q + e2;
        vr = multiply_shift(mv, SERVO_POW5[i], shift);
        vp = multiply_shift(mp, SERVO_POW5[i], shift);
        vm = multiply_shift(mm, SERVO_POW5[i], shift);
        /* exact quotients: 2^q divides x * 5^i iff it divides x */
        vr_zeros = multiple_of_power_of_2(mv, q);
        if (even)
            vm_zeros = multiple_of_power_of_2(mm, q);
        else
            vp -= (uint64_t)multiple_of_power_of_2(mp, q);
    }

    int32_t removed = 0;
    uint32_t last = 0; /* the last digit removed from vr */
    uint64_t output;
    if (vm_zeros || vr_zeros) {
        while (vp / 10 > vm / 10) {
            vm_zeros &= vm % 10 == 0;
            vr_zeros &= last == 0;
            last = (uint32_t)(vr % 10);
            vr /= 10, vp /= 10, vm /= 10, ++removed;
        }
        if (vm_zeros) { /* the lower end itself is in the interval: its trailing zeros can go too */
            while (vm % 10 == 0) {
                vr_zeros &= last == 0;
                last = (uint32_t)(vr % 10);
                vr /= 10, vp /= 10, vm /= 10, ++removed;
            }
        }
        if (vr_zeros && last == 5 && vr % 2 == 0)
            last = 4; /* exactly halfway: to the even digit */
        output = vr + ((vr == vm && (!even || !vm_zeros)) || last >= 5);
    } else {
        /* the common case: no exact end and no tie; two digits at a time while both can go */
        int round_up = 0;
        while (vp / 100 > vm / 100) {
            round_up = vr % 100 >= 50;
            vr /= 100, vp /= 100, vm /= 100, removed += 2;
        }
        while (vp / 10 > vm / 10) {
            round_up = vr % 10 >= 5;
            vr /= 10, vp /= 10, vm /= 10, ++removed;
        }
        output = vr + (vr == vm || round_up);
    }
    *digits = output;
    *exponent = e10 + removed;
}

/* The decimal digits of value, the last one just before `end`; returns where the first is. */
static char *write_digits(uint64_t value, char *end)
{
    while (value >= 100000000) { /* eight digits in 32-bit arithmetic: two halves, two pairs each */
        const uint32_t eight = (uint32_t)(value % 100000000);
        const uint32_t high = eight / 10000, low = eight % 10000;
        value /= 100000000;
        memcpy(end - 2, SERVO_DIGIT_PAIRS + 2 * (low % 100), 2);
        memcpy(end - 4, SERVO_DIGIT_PAIRS + 2 * (low / 100), 2);
        memcpy(end - 6, SERVO_DIGIT_PAIRS + 2 * (high % 100), 2);
        memcpy(end - 8, SERVO_DIGIT_PAIRS + 2 * (high / 100), 2);
        end -= 8;
    }
    uint32_t rest = (uint32_t)value;
    while (rest >= 100) {
        end -= 2;
        memcpy(end, SERVO_DIGIT_PAIRS + 2 * (rest % 100), 2);
        rest /= 100;
    }
    if (rest >= 10) {
        end -= 2;
        memcpy(end, SERVO_DIGIT_PAIRS + 2 * rest, 2);
    } else {
        *--end = (char)('0' + rest);
    }
    return end;
}

#define SERVO_REPR_MAX 24 /* -1.2345678901234567e-308; stepping.py allows one more per value */

/* repr(value) at text (at most SERVO_REPR_MAX characters); returns the end of what it wrote. */
static char *write_repr(double value, char *text)
{
    uint64_t bits;
    memcpy(&bits, &value, sizeof bits);
    const uint64_t fraction = bits & ((UINT64_C(1) << 52) - 1);
    const uint32_t biased_exponent = (uint32_t)(bits >> 52) & 0x7ff;
    if (biased_exponent == 0x7ff && fraction) { /* every NaN, whatever its sign: nan */
        memcpy(text, "nan", 3);
        return text + 3;
    }
    if (bits >> 63)
        *text++ = '-';
    if (biased_exponent == 0x7ff) {
        memcpy(text, "inf", 3);
        return text + 3;
    }
    if (biased_exponent == 0 && fraction == 0) {
        memcpy(text, "0.0", 3);
        return text + 3;
    }
    uint64_t digits;
    int32_t exponent;
    shortest_decimal(fraction, biased_exponent, &digits, &exponent);
    int32_t n = 17; /* the number of digits: at most 17 (Ryu's bound, as repr's) */
    while (n > 1 && digits < SERVO_POW10[n - 1])
        --n;
    const int32_t point = exponent + n; /* value = 0.d1..dn * 10^point */
    if (point <= -4 || point > 16) { /* d1.d2..dne+XX, as repr switches to it */
        write_digits(digits, text + 1 + n);
        text[0] = text[1];
        if (n > 1) {
            text[1] = '.';
            text += 1 + n;
        } else {
            text += 1;
        }
        int32_t e = point - 1;
        *text++ = 'e';
        *text++ = e < 0 ? '-' : '+';
        e = e < 0 ? -e : e;
        if (e >= 100) {
            *text++ = (char)('0' + e / 100);
            e %= 100;
        }
        memcpy(text, SERVO_DIGIT_PAIRS + 2 * e, 2);
        text += 2;
    } else if (point <= 0) { /* 0.000ddd; the zeros not needed are overwritten by the digits */
        memcpy(text, "0.000", 5);
        text += 2 - point;
        write_digits(digits, text + n);
        text += n;
    } else if (point >= n) { /* an integer: ddd000.0 */
        write_digits(digits, text + n);
        text += n;
        for (int32_t k = n; k < point; ++k)
            *text++ = '0';
        memcpy(text, ".0", 2);
        text += 2;
    } else { /* ddd.ddd: the digits one place right, then the integer part back over them */
        write_digits(digits, text + 1 + n);
        for (int32_t k = 0; k < point; ++k)
            text[k] = text[k + 1];
        text[point] = '.';
        text += 1 + n;
    }
    return text;
}

/*
 * The CSV text of rows x columns doubles (row after row): each value as
 * repr(float) writes it, ',' between the values of a row, '\n' after each row.
 * Returns the number of bytes written, or -1 (nothing written) when capacity
 * is below rows * columns * (SERVO_REPR_MAX + 1).
 */
long servo_csv_rows(const double *values, size_t rows, size_t columns, char *text, size_t capacity)
{
    if (columns == 0 || rows == 0)
        return 0;
    if (capacity / (SERVO_REPR_MAX + 1) / columns < rows)
        return -1;
    char *start = text;
    for (size_t r = 0; r < rows; ++r) {
        const double *row = values + r * columns;
        for (size_t c = 0; c < columns; ++c) {
            text = write_repr(row[c], text);
            *text++ = c + 1 < columns ? ',' : '\n';
        }
    }
    return (long)(text - start);
}
