"""Counter-based random streams: exogenous noise as a pure function of (episode key, step, channel).

Nothing per-step is drawn at reset or stored: the kernel computes the noise of step ``k`` when it needs it,

    bits   = splitmix64(key + (k·PAIRS + pair + 1) · γ)                       (one 64-bit hash per pair)
    u1, u2 = ((bits >> 32) + ½) · 2⁻³², ((bits & (2³² − 1)) + ½) · 2⁻³²       (two uniforms in (0, 1))
    z1, z2 = √(−2 ln u1) · cos(2π u2), √(−2 ln u1) · sin(2π u2)            (Box–Muller: two N(0, 1))

(cos and sin of 2π·u2 by quarter-turn reduction and Taylor polynomials, error < 1e-12: about 20 % of the
kernel's time went into the two libm calls per pair).

with ``γ = 0x9E3779B97F4A7C15`` and SplitMix64's finalizer (Steele, Lea & Flood, "Fast splittable
pseudorandom number generators", OOPSLA 2014; the mixer is Stafford's "Mix13"). ``splitmix64(key + n·γ)`` is
exactly the n-th output of a SplitMix64 generator seeded with ``key``, a generator that passes BigCrush, so
one episode's normals are that well-tested sequence read at random positions; two episodes' keys are
independent 64-bit draws from ``env.np_random``, so their streams overlap only if two keys land within a few
thousand γ-steps of each other (probability ~1e-15 per pair of episodes).

Why Box–Muller: it is exact (no approximation error in the tails, unlike rational inverse-CDF
approximations), branch-free (the scalar-style kernel has no value branches) and gives two normals per hash.
The 32-bit uniforms bound |z| below √(2·33·ln 2) ≈ 6.8 (a tail of probability ~1e-11, never reached in
practice). Every helper here is :func:`~quad_attitude_env.jit.jitable`: the numpy backend runs it on uint64
arrays or scalars, numba compiles it, and the two agree to the last bit on the integers and to rounding on
``log``/``cos``/``sin``.

Channels: :data:`PAIRS` pairs of normals per physics substep, named in :data:`CHANNELS` (the sensor noise).
The models of :mod:`quad_attitude_env.models` draw from their own streams instead (:func:`stream_key`,
:func:`stream_uniform`, :func:`stream_normal_pair`): the episode key hashed with the model's name, so adding
a model moves no other model's draws.
"""

from __future__ import annotations

import numpy as np

from .jit import jitable, select

CHANNELS = (
    "sensor_roll",
    "sensor_pitch",
    "sensor_yaw",
    "sensor_p",
    "sensor_q",
    "sensor_r",
)
"""Standard-normal channels per control step, in stream order (channel ``c`` is pair ``c // 2``, half ``c % 2``)."""
PAIRS = (len(CHANNELS) + 1) // 2
"""Hashes per control step."""
PAIR_SENSOR = CHANNELS.index("sensor_roll") // 2
"""First of the three pairs (roll, pitch, yaw, p, q, r) of the sensor noise."""

_GAMMA = np.uint64(0x9E3779B97F4A7C15)
_M1 = np.uint64(0xBF58476D1CE4E5B9)
_M2 = np.uint64(0x94D049BB133111EB)
_S30, _S27, _S31, _S32 = np.uint64(30), np.uint64(27), np.uint64(31), np.uint64(32)
_LOW32 = np.uint64(0xFFFFFFFF)
_ONE = np.uint64(1)
_PAIRS = np.uint64(PAIRS)
_TWO_M32 = 2.0**-32


@jitable
def splitmix64(z):
    """SplitMix64's output function (a bijection of uint64; wrapping arithmetic)."""
    z = (z ^ (z >> _S30)) * _M1
    z = (z ^ (z >> _S27)) * _M2
    return z ^ (z >> _S31)


@jitable
def normal_pair(key, k, pair):
    """Two independent standard normals of stream ``pair`` at control step ``k`` of the episode ``key``
    (uint64). ``k`` and ``pair`` are non-negative ints (or int arrays under numpy)."""
    n = np.uint64(k) * _PAIRS + np.uint64(pair) + _ONE
    bits = splitmix64(key + n * _GAMMA)
    u1 = (np.float64(bits >> _S32) + 0.5) * _TWO_M32
    u2 = (np.float64(bits & _LOW32) + 0.5) * _TWO_M32
    r = np.sqrt(-2.0 * np.log(u1))
    c, s = _cos_sin_turn(u2)
    return r * c, r * s


@jitable
def _cos_sin_turn(u):
    """``(cos 2πu, sin 2πu)`` for u in (0, 1): the nearest quarter turn, then Taylor polynomials on
    |x| ≤ π/4 (error < 1e-12, two multiply-add chains instead of two libm calls)."""
    v = 4.0 * u
    q = np.floor(v + 0.5)
    x = (v - q) * (0.5 * np.pi)
    x2 = x * x
    s = x * (1.0 + x2 * (-1.0 / 6 + x2 * (1.0 / 120 + x2 * (-1.0 / 5040 + x2 * (1.0 / 362880 - x2 / 39916800)))))
    c = 1.0 + x2 * (
        -0.5 + x2 * (1.0 / 24 + x2 * (-1.0 / 720 + x2 * (1.0 / 40320 + x2 * (-1.0 / 3628800 + x2 / 479001600))))
    )
    quarter = q - 4.0 * np.floor(q * 0.25)  # 0, 1, 2, 3
    cos = select(quarter == 0.0, c, select(quarter == 1.0, -s, select(quarter == 2.0, -c, s)))
    sin = select(quarter == 0.0, s, select(quarter == 1.0, c, select(quarter == 2.0, -s, -c)))
    return cos, sin


def normals(keys: np.ndarray, steps: np.ndarray | int) -> np.ndarray:
    """Every channel's normal, ``(len(keys), len(steps), len(CHANNELS))`` float64: the numpy form of what the
    kernel computes (for tests and analysis)."""
    keys = np.asarray(keys, dtype=np.uint64).reshape(-1, 1)
    steps = np.arange(steps) if np.isscalar(steps) else np.asarray(steps)
    ks = steps.astype(np.uint64).reshape(1, -1)
    out = np.empty((keys.shape[0], ks.shape[1], 2 * PAIRS))
    with np.errstate(over="ignore"):
        for p in range(PAIRS):
            z1, z2 = normal_pair(keys, ks, p)
            out[:, :, 2 * p], out[:, :, 2 * p + 1] = z1, z2
    return out[:, :, : len(CHANNELS)]


# ---- per-model streams -----------------------------------------------------------------------------------
def stream_salt(name: str) -> int:
    """The 64-bit salt of model ``name``'s stream (the first 8 bytes of SHA-256 of the name): a model's
    draws depend on its name and the episode key only, so adding or removing a model shifts no other's."""
    import hashlib

    return int.from_bytes(hashlib.sha256(name.encode()).digest()[:8], "little")


@jitable
def stream_key(key, salt):
    """The key of the stream ``salt`` (uint64, :func:`stream_salt`) of the episode ``key``."""
    return splitmix64(key ^ salt)


@jitable
def stream_uniform(stream, j):
    """Per-episode uniform number ``j`` (0, 1, ...) of a model's stream, in (0, 1) (53 bits); the per-episode
    draws and the per-step normals (:func:`stream_normal_pair`) of one stream never share a counter."""
    bits = splitmix64(stream - (np.uint64(j) + _ONE) * _GAMMA)
    return (np.float64(bits >> np.uint64(11)) + 0.5) * 2.0**-53


@jitable
def stream_normal_pair(stream, n):
    """Two independent standard normals number ``n`` (0, 1, ...) of a model's stream (as :func:`normal_pair`:
    a model with ``P`` pairs per control step uses ``n = k·P + pair``)."""
    bits = splitmix64(stream + (np.uint64(n) + _ONE) * _GAMMA)
    u1 = (np.float64(bits >> _S32) + 0.5) * _TWO_M32
    u2 = (np.float64(bits & _LOW32) + 0.5) * _TWO_M32
    r = np.sqrt(-2.0 * np.log(u1))
    c, s = _cos_sin_turn(u2)
    return r * c, r * s
