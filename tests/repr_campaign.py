"""The C writer of the CSV text against Python's ``repr``, on many random doubles.

Usage::

    python tests/repr_campaign.py [--count 100000000] [--processes 2] [--block 1000000] [--seed 1]

Every block of ``--block`` random 64-bit patterns (every exponent, sign,
subnormals, infinities and NaNs alike; block ``b`` drawn from the seed
``(--seed, b)``, so any block can be drawn again) is written as one column
by ``servo_csv_rows`` (:func:`servo_cosim.scenarios.engine.stepping.csv_text`)
and by ``repr`` of each value, and the two texts are compared value by
value. The blocks are shared among ``--processes`` worker processes.

It prints the number of values compared and of values whose texts differ
(with the first few, as bit patterns), and exits 1 on any difference. The
test suite compares a few hundred thousand values of every kind
(``tests/test_csv_repr.py``).
"""
import argparse
from concurrent.futures import ProcessPoolExecutor
import sys
import time

import numpy as np
from tqdm import tqdm

from servo_cosim.scenarios.engine import stepping


def compare_block(seed, block, size):
    """(values compared, [(bit pattern, C text, repr) of each difference]) for one block."""
    bits = np.random.default_rng([seed, block]).integers(0, 2 ** 64, size=size, dtype=np.uint64)
    values = bits.view(np.float64)
    text = stepping.csv_text(values.reshape(-1, 1))
    if text is None:
        raise RuntimeError("the master's C library is not built (`servo-cosim build`)")
    expected = "\n".join(map(repr, values.tolist())) + "\n"
    if text == expected:
        return size, []
    return size, [(int(b), got, want) for b, got, want in zip(bits.tolist(), text.split("\n"), expected.split("\n"))
                  if got != want]


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--count", type=int, default=100_000_000, help="random doubles (default 10^8)")
    parser.add_argument("--processes", type=int, default=2, help="worker processes (default 2)")
    parser.add_argument("--block", type=int, default=1_000_000, help="doubles per block (default 10^6)")
    parser.add_argument("--seed", type=int, default=1)
    args = parser.parse_args(argv)
    if not stepping.ensure_built(print):
        return 2
    blocks = [(args.seed, b, min(args.block, args.count - b * args.block))
              for b in range(-(-args.count // args.block))]
    compared, differences = 0, []
    started = time.perf_counter()
    with ProcessPoolExecutor(args.processes) as pool:
        for size, found in tqdm(pool.map(compare_block, *zip(*blocks)), total=len(blocks), unit="block"):
            compared += size
            differences += found
    print(f"{compared} values compared (seed {args.seed}, {time.perf_counter() - started:.0f} s), "
          f"{len(differences)} differ from repr")
    for bits, got, want in differences[:10]:
        print(f"  0x{bits:016x}: C {got!r}, repr {want!r}")
    return 1 if differences else 0


if __name__ == "__main__":
    sys.exit(main())
