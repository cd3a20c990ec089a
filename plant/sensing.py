"""The joint's sensors: an encoder with measurement noise and a noisy velocity reading.

``q_measured = quantize(q + n_q)`` with ``n_q ~ N(0, position_noise_std^2)``
(the noise acts on the analogue reading, before the encoder's quantization
to ``encoder_resolution``), and ``qd_measured = qd + n_v`` with ``n_v ~ N(0,
velocity_noise_std^2)``. One seeded generator (``noise_seed``) draws both,
the position sample first, each only when its standard deviation is > 0, one
draw per reading (when initialization ends and at the end of every step). With both
standard deviations 0 the readings are exactly ``quantize(q)`` and ``qd`` and
the generator is never used.

The generator is the standard library's Mersenne Twister
(:class:`random.Random`, :meth:`random.Random.normalvariate`, which keeps no
cached second sample): its state, 624 words and an index, is part of the
joint's state, so a restored state continues the same sequence bit for bit.

Standard library only: this module runs inside the FMU.
"""
from math import floor as _floor
import random

__all__ = ["Sensing", "STATE_LENGTH"]

_MT_WORDS = 624  # words of the Mersenne Twister's state
_MT_VERSION = 3  # random.Random.getstate()'s layout version
#: Entries of :meth:`Sensing.get_state`: q_measured, qd_measured, the 624 words and the index.
STATE_LENGTH = 2 + _MT_WORDS + 1


class Sensing:
    """Encoder and velocity readings of one joint.

    Parameters
    ----------
    resolution : float
        Encoder resolution [rad], 0 for an ideal encoder.
    position_noise_std : float
        Standard deviation of the position noise [rad], >= 0.
    velocity_noise_std : float
        Standard deviation of the velocity noise [rad/s], >= 0.
    seed : int
        Seed of the generator; the same seed gives the same sequence.
    """

    def __init__(self, resolution, position_noise_std, velocity_noise_std, seed):
        self.resolution = float(resolution)
        self.position_noise_std = float(position_noise_std)
        self.velocity_noise_std = float(velocity_noise_std)
        self._generator = random.Random(int(seed))
        self.q_measured = 0.0
        self.qd_measured = 0.0

    def read(self, q, qd):
        """Take the readings of position ``q`` [rad] and velocity ``qd`` [rad/s]; returns both."""
        if self.position_noise_std > 0.0:
            q = q + self._generator.normalvariate(0.0, self.position_noise_std)
        if self.velocity_noise_std > 0.0:
            qd = qd + self._generator.normalvariate(0.0, self.velocity_noise_std)
        r = self.resolution
        self.q_measured = q if r == 0.0 else r * _floor(q / r + 0.5)
        self.qd_measured = qd
        return self.q_measured, qd

    def get_state(self):
        """The last readings and the generator's state, :data:`STATE_LENGTH` numbers."""
        _, words, _ = self._generator.getstate()
        return (self.q_measured, self.qd_measured) + words

    def set_state(self, state):
        """Restore :meth:`get_state`'s numbers; ValueError when they cannot be a generator's state."""
        state = tuple(state)
        if len(state) != STATE_LENGTH:
            raise ValueError(f"the sensing state has {len(state)} entries, expected {STATE_LENGTH}")
        words = state[2:]
        for i, word in enumerate(words[:-1]):
            if isinstance(word, bool) or not isinstance(word, int) or not 0 <= word < 2 ** 32:
                raise ValueError(f"noise generator word {i} = {word!r} is not a 32-bit unsigned integer")
        index = words[-1]
        if isinstance(index, bool) or not isinstance(index, int) or not 0 <= index <= _MT_WORDS:
            raise ValueError(f"noise generator index = {index!r} is not in 0..{_MT_WORDS}")
        if not any(words[:-1]):
            raise ValueError("noise generator words are all 0, which no seed gives (the generator would stall)")
        self._generator.setstate((_MT_VERSION, tuple(words), None))
        self.q_measured, self.qd_measured = float(state[0]), float(state[1])
