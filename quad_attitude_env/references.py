"""Attitude references: what the attitude should be at time t, drawn once per episode.

Kinds (``ReferenceConfig.kind``):

- ``paper``: the paper's fixed trajectory, φ_d = 5 sin(2t + 20°), θ_d = 5 cos(1.5t + 10°), ψ_d = 10 sin(4t + 40°) [deg];
- ``random``: per axis a sum of sinusoids ``Σ_k A_k sin(ω_k t + φ_k)`` with random frequency, phase and weight;
- ``steps``: per axis piecewise-constant levels (random steps and doublets), rates 0;
- ``chirp``: per axis a logarithmic sine sweep from f0 to f1 over the episode;
- ``custom``: a user table (time, angles), linearly interpolated;
- ``mix``: per episode one of ``mix_kinds`` (a subset of random, steps, chirp), chosen uniformly.

Every kind is packed into one float64 row per env (:meth:`ReferenceConfig.sample_row`) and evaluated by one
scalar-style formula (:func:`reference_at`, numba- or numpy-run; :func:`evaluate_rows` is its numpy form). The
row is a sum of three sections, each present with a count in the header:

``[W, kind, K, C, NK, B | sines: 3·(A, A·ω, ω, φ)·K | chirps: 3·C·(A, A·2πf0, k, c) | tables: 3·NK·(t, y, s)]``
(sines: per axis the K amplitudes, then the K products A·ω, the K ω, the K φ; chirps and tables: per axis, per
chirp or knot, its fields).

- sines: ``y = Σ A sin(ω t + φ)``, ``ẏ = Σ (A·ω) cos(ω t + φ)``;
- chirp (C ∈ {0, 1}): ``y = A sin(c (e^{kt} − 1))``, ``ẏ = (A·2πf0) e^{kt} cos(c (e^{kt} − 1))`` with
  ``k = ln(f1/f0)/T`` and ``c = 2πf0/k``: the instantaneous frequency is ``f0·e^{kt}``, f0 at t = 0 and f1 at t = T;
- tables (NK knots per axis, NK = 2^B, padded by repeating the last knot): ``y = y_m + s_m·max(t − t_m, 0)``,
  ``ẏ = s_m`` if ``t ≥ t_m`` else 0, at the last knot m with ``t_m ≤ t`` (the first knot before the table), found
  by a branch-free binary search of B probes. ``s`` is precomputed at sample time (0 at the last knot: the
  table holds its last value).
"""

from __future__ import annotations

import dataclasses
import functools
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from .jit import default_backend, jitable, njit, select
from .validation import check_fields

KINDS = ("paper", "random", "steps", "chirp", "custom", "mix")
"""Valid ``ReferenceConfig.kind`` values; a row's ``kind`` header field is the index in this tuple."""
MIXABLE = ("random", "steps", "chirp")
"""Kinds a ``mix`` reference may draw from (``ReferenceConfig.mix_kinds``)."""

# Packed row layout: header fields (offsets from the row's base), then the sections.
H_WIDTH, H_KIND, H_SINES, H_CHIRPS, H_KNOTS, H_BITS = 0, 1, 2, 3, 4, 5
HEADER = 6
SINE_FIELDS = 4  # per axis K values each of A, A·ω, ω, φ
CHIRP_FIELDS = 4  # A, A·2πf0, k, c
KNOT_FIELDS = 3  # t, y, slope
MAX_KNOTS = 4096
"""Largest table (knots per axis, after padding to a power of two) a row may hold."""


# The paper: φ_d = 5 sin(2t + 20°), θ_d = 5 cos(1.5t + 10°) = 5 sin(1.5t + 100°), ψ_d = 10 sin(4t + 40°) [deg].
PAPER_AMPLITUDE_DEG = (5.0, 5.0, 10.0)
PAPER_OMEGA = (2.0, 1.5, 4.0)
PAPER_PHASE_DEG = (20.0, 100.0, 40.0)


def _pair(name: str, value, positive: bool = True) -> tuple[float, float]:
    """A validated ``(low, high)`` range of finite numbers with 0 < low <= high (or 0 <= low if not positive)."""
    try:
        lo, hi = (float(v) for v in value)
    except (TypeError, ValueError):
        raise ValueError(f"reference {name} must be a (low, high) pair, got {value!r}") from None
    if not (math.isfinite(lo) and math.isfinite(hi)) or not (lo > 0 if positive else lo >= 0) or lo > hi:
        raise ValueError(f"reference {name} must satisfy 0 < low <= high (finite), got {value!r}")
    return lo, hi


@dataclass(frozen=True)
class ReferenceConfig:
    """How references are drawn each episode (see the module docstring for the kinds and formulas).

    - ``random``: per axis, ``components`` sinusoids with frequencies uniform in ``frequency_hz``, uniform
      phases and random positive weights that sum to a peak amplitude drawn uniformly in [0.5, 1]·``amplitude_deg``;
      so |y_d| ≤ amplitude and |ẏ_d| ≤ amplitude·2π·max(frequency_hz).
    - ``steps``: per axis, level 0 for a first hold, then a sequence of events until the episode ends: with
      probability ``doublet_probability`` a doublet (two holds of equal length at +a then −a), else one step to a
      new level. Levels alternate in sign, with magnitude a uniform in [0.2, 1]·``amplitude_deg``, so every jump
      is at least 0.2·amplitude and |level| ≤ amplitude; hold times are uniform in ``hold_s``. A step has no
      finite rate: the reference rates are 0 everywhere (the jump is not a rate).
    - ``chirp``: per axis, amplitude ``amplitude_deg``, a logarithmic sweep from ``chirp_hz[0]`` at t = 0 to
      ``chirp_hz[1]`` at the episode's end (equal time per decade, so the low decades of a Bode estimate get as much
      time as the high ones, where a linear sweep would spend most of it near f1); it starts at angle 0 and keeps
      sweeping past the end.
    - ``mix``: per episode one kind of ``mix_kinds``, uniformly, drawn with this config's fields. The row holds
      the sections of every kind in ``mix_kinds`` (their layouts as above), the unused ones zero (a zero section
      evaluates to 0), so every episode of a mix shares one layout.
    - ``custom``: ``time`` (n,) [s] strictly increasing and ``angles`` (n, 3) [rad], linearly interpolated; the
      rates are the interpolant's slope; before ``time[0]`` it holds ``angles[0]`` and after ``time[-1]`` it
      holds ``angles[-1]``, both at rate 0. Arrays given are stored as tuples (the config stays hashable).
    """

    kind: str = "random"
    amplitude_deg: tuple[float, float, float] = (15.0, 15.0, 30.0)
    """Peak amplitude per axis (roll, pitch, yaw) [deg] (random, steps and chirp kinds), each in [0, 80]."""
    frequency_hz: tuple[float, float] = (0.05, 0.6)
    """Range of component frequencies [Hz] (random kind)."""
    components: int = 3
    """Sinusoids per axis (random kind)."""
    hold_s: tuple[float, float] = (0.5, 2.0)
    """Range of step hold times [s] (steps kind)."""
    doublet_probability: float = 0.3
    """Probability that a step event is a doublet (steps kind)."""
    chirp_hz: tuple[float, float] = (0.1, 5.0)
    """Sweep start and end frequency f0 < f1 [Hz] (chirp kind)."""
    time: tuple[float, ...] = ()
    """Table times (n,) [s], strictly increasing (custom kind)."""
    angles: tuple[tuple[float, float, float], ...] = ()
    """Table angles (n, 3) [rad] (custom kind)."""
    mix_kinds: tuple[str, ...] = MIXABLE
    """Kinds a ``mix`` reference draws from, uniformly per episode (mix kind)."""

    def __post_init__(self) -> None:
        check_fields(self, "reference")
        if self.kind not in KINDS:
            raise ValueError(f"reference kind must be one of {list(KINDS)}, got {self.kind!r}")
        amp = tuple(float(a) for a in np.ravel(self.amplitude_deg))
        if len(amp) != 3 or any(not 0 <= a <= 80 for a in amp):
            raise ValueError(f"reference amplitude_deg must be 3 values in [0, 80], got {self.amplitude_deg!r}")
        object.__setattr__(self, "amplitude_deg", amp)
        object.__setattr__(self, "frequency_hz", _pair("frequency_hz", self.frequency_hz))
        if int(self.components) != self.components or self.components < 1:
            raise ValueError(f"reference components must be an integer >= 1, got {self.components!r}")
        object.__setattr__(self, "components", int(self.components))
        object.__setattr__(self, "hold_s", _pair("hold_s", self.hold_s))
        if not 0.0 <= self.doublet_probability <= 1.0:
            raise ValueError(f"reference doublet_probability must be in [0, 1], got {self.doublet_probability!r}")
        f0, f1 = _pair("chirp_hz", self.chirp_hz)
        if not f0 < f1:
            raise ValueError(f"reference chirp_hz must satisfy 0 < f0 < f1, got {self.chirp_hz!r}")
        object.__setattr__(self, "chirp_hz", (f0, f1))
        mix = tuple(str(k) for k in np.ravel(np.asarray(self.mix_kinds, dtype=object)))
        if not mix or len(set(mix)) != len(mix) or any(k not in MIXABLE for k in mix):
            raise ValueError(
                f"reference mix_kinds must be distinct kinds of {list(MIXABLE)}, at least one, got {self.mix_kinds!r}"
            )
        object.__setattr__(self, "mix_kinds", mix)
        self._validate_table()

    def _validate_table(self) -> None:
        time = np.asarray(self.time, dtype=float)
        angles = np.asarray(self.angles, dtype=float)
        if self.kind != "custom":
            if time.size or angles.size:
                raise ValueError(f"reference time/angles are for kind 'custom' only, got kind {self.kind!r}")
            object.__setattr__(self, "time", ())
            object.__setattr__(self, "angles", ())
            return
        if time.ndim != 1 or time.size < 1:
            raise ValueError(f"reference time must have shape (n,) with n >= 1, got shape {time.shape}")
        if angles.shape != (time.size, 3):
            raise ValueError(f"reference angles must have shape (n, 3) = ({time.size}, 3), got {angles.shape}")
        if not np.all(np.isfinite(time)):
            raise ValueError("reference time must be finite")
        if not np.all(np.isfinite(angles)):
            raise ValueError("reference angles must be finite")
        if np.any(np.diff(time) <= 0):
            raise ValueError("reference time must be strictly increasing")
        if _pow2(time.size) > MAX_KNOTS:
            raise ValueError(f"reference time has {time.size} points, at most {MAX_KNOTS} are supported")
        object.__setattr__(self, "time", tuple(time.tolist()))
        object.__setattr__(self, "angles", tuple(tuple(row) for row in angles.tolist()))

    def with_bandwidth(self, scale: float) -> ReferenceConfig:
        """This config with its frequency content scaled by ``scale`` > 0: the upper bound of ``frequency_hz``
        (random sines) and f1 of ``chirp_hz`` (chirp); a lower bound above the new upper one is lowered to it (the
        chirp's f0 to half of f1). Steps and custom tables are unchanged."""
        if not (math.isfinite(scale) and scale > 0):
            raise ValueError(f"reference bandwidth scale must be a finite number > 0, got {scale!r}")
        lo, hi = self.frequency_hz
        f0, f1 = self.chirp_hz
        hi, f1 = hi * scale, f1 * scale
        return dataclasses.replace(self, frequency_hz=(min(lo, hi), hi), chirp_hz=(min(f0, 0.5 * f1), f1))

    # ---- packed rows (every kind) ----------------------------------------------------------------------
    def _counts(self, episode_seconds: float) -> tuple[int, int, int]:
        """(sines K, chirps C, table knots NK) per axis of a row."""
        if not (math.isfinite(episode_seconds) and episode_seconds > 0):
            raise ValueError(f"episode_seconds must be a finite number > 0, got {episode_seconds!r}")
        if self.kind == "mix":
            counts = [self._sub(kind)._counts(episode_seconds) for kind in self.mix_kinds]
            return tuple(max(c[i] for c in counts) for i in range(3))
        if self.kind in ("paper", "random"):
            return (1 if self.kind == "paper" else self.components), 0, 0
        if self.kind == "chirp":
            return 0, 1, 0
        if self.kind == "custom":
            return 0, 0, _pow2(len(self.time))
        knots = _pow2(_max_step_knots(self.hold_s[0], episode_seconds))
        if knots > MAX_KNOTS:
            raise ValueError(
                f"reference hold_s low {self.hold_s[0]} s gives {knots} knots over {episode_seconds} s, "
                f"at most {MAX_KNOTS} are supported"
            )
        return 0, 0, knots

    def packed_width(self, episode_seconds: float) -> int:
        """Width W of one env's packed row for an episode of ``episode_seconds`` [s]."""
        k, c, nk = self._counts(episode_seconds)
        return HEADER + 3 * (k * SINE_FIELDS + c * CHIRP_FIELDS + nk * KNOT_FIELDS)

    def sample_row(
        self,
        rng: np.random.Generator,
        episode_seconds: float,
        out: np.ndarray | None = None,
        backend: str | None = None,
    ) -> np.ndarray:
        """One env's packed row (W,) float64, evaluated by :func:`reference_at`; written into ``out`` (W,) when
        given (and returned). ``backend`` maps the ``random`` kind's uniforms (:func:`map_random_sines`).

        Draws from ``rng`` only, a fixed amount whatever the values: ``paper``, ``chirp`` and ``custom`` draw
        nothing (their row is a copy of one built once per episode length); ``random`` draws
        ``u = rng.random((3, 3K + 1))``, per axis K weights ``0.2 + 0.8·u``, the peak factor ``0.5 + 0.5·u``, K
        frequencies uniform in ``frequency_hz`` and K phases uniform in [−π, π); ``steps`` draws
        ``u = rng.random((3, E, 4))``, E = the row's knot capacity: for axis j, ``u[j, 0, 0]`` gives the first
        level's sign and ``u[j, 0, 3]`` the first hold, and event e ≥ 1 uses ``u[j, e, 1:4]`` (doublet or step,
        magnitude, hold); the unused entries are discarded."""
        template = self._template(episode_seconds)
        if out is None:
            row = template.copy()
        else:
            row = out
            row[:] = template
        if self.kind == "mix":
            return self._sample_mix(row, rng, episode_seconds, backend)
        k, nk = int(template[H_SINES]), int(template[H_KNOTS])
        if self.kind == "random":
            self._draw_random(row[None], [rng], k, backend)
        elif self.kind == "steps":
            table = _table(*self._draw_steps(rng, nk, episode_seconds), nk, interpolate=False)
            row[HEADER : HEADER + 3 * nk * KNOT_FIELDS] = table.ravel()
        return row

    def sample_rows(
        self,
        rngs: Sequence[np.random.Generator],
        episode_seconds: float,
        out: np.ndarray | None = None,
        backend: str | None = None,
    ) -> np.ndarray:
        """The packed rows (M, W) of M envs, row ``j`` drawn from ``rngs[j]`` only, exactly as
        :meth:`sample_row` draws it; written into ``out`` (M, W) when given (and returned). The ``random`` kind
        maps the rows' uniforms to their sines in one call of :func:`map_random_sines` (row by row, so a row does
        not depend on the batch it is drawn in), the other kinds row by row."""
        template = self._template(episode_seconds)
        rows = np.empty((len(rngs), template.size)) if out is None else out
        if self.kind != "random":
            for j, rng in enumerate(rngs):
                self.sample_row(rng, episode_seconds, rows[j], backend)
            return rows
        rows[:] = template
        self._draw_random(rows, rngs, int(template[H_SINES]), backend)
        return rows

    def _draw_random(
        self, rows: np.ndarray, rngs: Sequence[np.random.Generator], k: int, backend: str | None
    ) -> None:
        """The ``random`` kind's draw into ``rows`` (M, W), already holding the template: ``rngs[j].random((3,
        3K + 1))`` for row ``j``, then their sines in one call of :func:`map_random_sines`."""
        m = len(rngs)
        u = np.empty((m, 3, 3 * k + 1))
        for j, rng in enumerate(rngs):
            rng.random(out=u[j])
        sines = rows[:, HEADER : HEADER + 3 * k * SINE_FIELDS].reshape(m, 3, SINE_FIELDS * k)
        map_random_sines(u, *self._uniform_maps(), sines, backend)

    def _sub(self, kind: str) -> ReferenceConfig:
        """This config as one of its ``mix_kinds`` (cached on the instance)."""
        subs = self.__dict__.setdefault("_subs", {})
        if kind not in subs:
            subs[kind] = dataclasses.replace(self, kind=kind)
        return subs[kind]

    def _sample_mix(
        self, row: np.ndarray, rng: np.random.Generator, episode_seconds: float, backend: str | None
    ) -> np.ndarray:
        """A ``mix`` row: ``u = rng.random()`` picks kind ``mix_kinds[floor(u·n)]``; then every kind of
        ``mix_kinds`` draws its row in order (a fixed amount) and the chosen one's sections are copied in."""
        kinds = self.mix_kinds
        chosen = kinds[min(int(rng.random() * len(kinds)), len(kinds) - 1)]
        k, c = int(row[H_SINES]), int(row[H_CHIRPS])
        offsets = {"random": HEADER, "chirp": HEADER + 3 * k * SINE_FIELDS}
        offsets["steps"] = offsets["chirp"] + 3 * c * CHIRP_FIELDS
        for kind in kinds:
            sub = self._sub(kind).sample_row(rng, episode_seconds, backend=backend)
            if kind == chosen:
                body = sub[HEADER:]
                row[offsets[kind] : offsets[kind] + body.size] = body
        return row

    def _uniform_maps(self) -> tuple[np.ndarray, np.ndarray]:
        """``(scale, offset)`` (3, 3K + 1) mapping uniforms on [0, 1) to the random kind's weights in [0.2, 1],
        peak amplitude in [0.5, 1]·amplitude [rad], ω [rad/s] and φ in [−π, π) (cached on the instance)."""
        if "_maps" not in self.__dict__:
            k, amp = self.components, np.deg2rad(self.amplitude_deg)[:, None]
            lo, hi = self.frequency_hz
            scale = np.concatenate([np.full((3, k), 0.8), 0.5 * amp, np.full((3, k), 2 * np.pi * (hi - lo))], axis=1)
            offset = np.concatenate([np.full((3, k), 0.2), 0.5 * amp, np.full((3, k), 2 * np.pi * lo)], axis=1)
            scale = np.concatenate([scale, np.full((3, k), 2 * np.pi)], axis=1)
            offset = np.concatenate([offset, np.full((3, k), -np.pi)], axis=1)
            self.__dict__["_maps"] = (scale, offset)
        return self.__dict__["_maps"]

    def _template(self, episode_seconds: float) -> np.ndarray:
        """The row of this config and episode length with everything that is not drawn filled in (cached on the
        instance: the config is frozen)."""
        cache = self.__dict__.setdefault("_rows", {})
        if episode_seconds in cache:
            return cache[episode_seconds]
        k, c, nk = self._counts(episode_seconds)
        row = np.zeros(self.packed_width(episode_seconds))
        bits = int(nk).bit_length() - 1 if nk else 0
        row[[H_WIDTH, H_KIND, H_SINES, H_CHIRPS, H_KNOTS, H_BITS]] = row.size, KINDS.index(self.kind), k, c, nk, bits
        body = row[HEADER:]  # a mix row starts with every section zero (filled by _sample_mix)
        if self.kind == "paper":
            amplitude, omega, phase = _paper_sines()
            sines = body[: 3 * SINE_FIELDS].reshape(3, SINE_FIELDS, 1)
            sines[:, 0], sines[:, 1], sines[:, 2], sines[:, 3] = amplitude, amplitude * omega, omega, phase
        elif self.kind == "chirp":
            rate, scale = chirp_coefficients(*self.chirp_hz, episode_seconds)
            amp = np.deg2rad(self.amplitude_deg)
            w0 = 2 * np.pi * self.chirp_hz[0]
            chirps = np.stack([amp, amp * w0, np.full(3, rate), np.full(3, scale)], axis=1)
            body[: 3 * CHIRP_FIELDS] = chirps.ravel()
        elif self.kind == "custom":
            t = np.broadcast_to(np.asarray(self.time)[None, :], (3, len(self.time)))
            body[: 3 * nk * KNOT_FIELDS] = _table(t, np.asarray(self.angles).T, nk, interpolate=True).ravel()
        row.flags.writeable = False
        cache[episode_seconds] = row
        return row

    def _draw_steps(self, rng: np.random.Generator, capacity: int, episode_seconds: float):
        """Knot times (3, n) [s] and levels (3, n) [rad] of one steps episode (n <= capacity)."""
        u = rng.random((3, capacity, 4))
        lo, hi = self.hold_s
        amp = np.deg2rad(self.amplitude_deg)
        times, levels = [], []
        for j in range(3):
            sign = 1.0 if u[j, 0, 0] < 0.5 else -1.0
            t, tj, yj = lo + (hi - lo) * u[j, 0, 3], [0.0], [0.0]
            e = 1
            while t < episode_seconds:
                magnitude = amp[j] * (0.2 + 0.8 * u[j, e, 2])
                hold = lo + (hi - lo) * u[j, e, 3]
                pieces = 2 if u[j, e, 1] < self.doublet_probability else 1
                for _ in range(pieces):
                    tj.append(t)
                    yj.append(sign * magnitude)
                    sign, t = -sign, t + hold
                e += 1
            times.append(tj)
            levels.append(yj)
        n = max(len(tj) for tj in times)
        pad = [(tj + tj[-1:] * (n - len(tj)), yj + yj[-1:] * (n - len(yj))) for tj, yj in zip(times, levels)]
        return np.array([p[0] for p in pad]), np.array([p[1] for p in pad])


def _paper_sines() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The paper's (amplitude [rad], omega [rad/s], phase [rad]), each (3, 1)."""
    shape = (3, 1)
    return (
        np.deg2rad(PAPER_AMPLITUDE_DEG).reshape(shape),
        np.asarray(PAPER_OMEGA, dtype=float).reshape(shape),
        np.deg2rad(PAPER_PHASE_DEG).reshape(shape),
    )


def chirp_coefficients(f0: float, f1: float, duration: float) -> tuple[float, float]:
    """``(k [1/s], c [rad])`` of the logarithmic sweep from ``f0`` to ``f1`` [Hz] over ``duration`` [s]: phase
    ``c·(e^{kt} − 1)``, instantaneous frequency ``f0·e^{kt}`` [Hz]."""
    k = math.log(f1 / f0) / duration
    return k, 2.0 * math.pi * f0 / k


def chirp_phase(t: np.ndarray | float, f0: float, f1: float, duration: float) -> tuple[np.ndarray, np.ndarray]:
    """Phase [rad] and instantaneous frequency [Hz] at ``t`` [s] of the chirp kind's sweep (its angle is
    ``amplitude · sin(phase)``)."""
    k, c = chirp_coefficients(f0, f1, duration)
    growth = np.exp(k * np.asarray(t, dtype=float))
    return c * (growth - 1.0), f0 * growth


def _pow2(n: int) -> int:
    """Smallest power of two >= n (n >= 1)."""
    return 1 << max(int(n) - 1, 0).bit_length()


def _max_step_knots(hold_low: float, episode_seconds: float) -> int:
    """Upper bound on the knots per axis of a steps episode: the first level, one per hold started before the
    end (each hold >= ``hold_low``), and the second half of a doublet started just before the end."""
    return 2 + math.ceil(episode_seconds / hold_low)


def _table(t: np.ndarray, y: np.ndarray, capacity: int, interpolate: bool) -> np.ndarray:
    """Packed knots (3, capacity, 3) = (time, value, slope) from times and values (3, n), padded by repeating the
    last knot. With ``interpolate`` the slope of segment m is (y[m+1] − y[m]) / (t[m+1] − t[m]) where the times
    differ, else 0, and 0 at the last knot; without, every slope is 0 (piecewise constant)."""
    n = t.shape[1]
    out = np.empty((3, capacity, KNOT_FIELDS))
    out[:, :n, 0], out[:, :n, 1], out[:, n:, 0], out[:, n:, 1] = t, y, t[:, -1:], y[:, -1:]
    out[..., 2] = 0.0
    if not interpolate:
        return out
    dt = np.diff(t, axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        out[:, : n - 1, 2] = np.where(dt > 0, np.diff(y, axis=1) / np.where(dt > 0, dt, 1.0), 0.0)
    return out


# ======================================================================================================
# The random kind's draw and the formula: scalar-style helpers, run by numba (scalar i) or numpy (index arrays
# or scalars).
# ======================================================================================================
@jitable
def _random_sines(i, u, scale, offset, sines):
    """The ``random`` kind's sines of rows ``i`` (an int, or an int array under numpy): from the uniforms
    ``u[i]`` (3, 3K + 1) (per axis K weights, the peak factor, K ω, K φ, mapped by ``u·scale + offset``) into
    ``sines[i]`` (3, 4K): per axis the K amplitudes ``weight · peak / Σ weights``, their products with ω, the
    K ω [rad/s] and the K φ [rad]. The weights are summed in order."""
    k = (u.shape[2] - 1) // 3
    for a in range(3):
        total = u[i, a, 0] * scale[a, 0] + offset[a, 0]
        for m in range(1, k):
            total = total + (u[i, a, m] * scale[a, m] + offset[a, m])
        factor = (u[i, a, k] * scale[a, k] + offset[a, k]) / total
        for m in range(k):
            amplitude = (u[i, a, m] * scale[a, m] + offset[a, m]) * factor
            omega = u[i, a, k + 1 + m] * scale[a, k + 1 + m] + offset[a, k + 1 + m]
            sines[i, a, m] = amplitude
            sines[i, a, k + m] = amplitude * omega
            sines[i, a, 2 * k + m] = omega
            sines[i, a, 3 * k + m] = u[i, a, 2 * k + 1 + m] * scale[a, 2 * k + 1 + m] + offset[a, 2 * k + 1 + m]


def _random_sines_rows(u, scale, offset, sines):
    for j in range(u.shape[0]):
        _random_sines(j, u, scale, offset, sines)


@functools.cache
def _compiled_random_sines_rows():
    return njit(_random_sines_rows)


def map_random_sines(
    u: np.ndarray, scale: np.ndarray, offset: np.ndarray, sines: np.ndarray, backend: str | None = None
) -> None:
    """Write the ``random`` kind's sines (M, 3, 4K) of M rows from their uniforms ``u`` (M, 3, 3K + 1) and the
    config's maps ``scale``, ``offset`` (3, 3K + 1) (:func:`_random_sines`): compiled on the ``"numba"`` backend
    (default :func:`~quad_attitude_env.jit.default_backend`), numpy otherwise (one row as scalars, more as
    columns); the same bits either way."""
    if (backend or default_backend()) == "numba":
        _compiled_random_sines_rows()(u, scale, offset, sines)
    else:
        _random_sines(0 if u.shape[0] == 1 else np.arange(u.shape[0]), u, scale, offset, sines)


@jitable
def _count(v):
    """A header count as an int (the largest over the rows when ``v`` is a column: rows evaluated together
    share one layout)."""
    return int(np.max(v))


@jitable
def _reference_axis(i, rows, base, t, j, nsin, nchirp, nknots, nbits):
    """Reference angle [rad] and Euler-angle rate [rad/s] of axis ``j`` at time ``t`` [s] of the row at ``base``."""
    val = 0.0 * t
    rate = 0.0 * t
    col = base + HEADER + j * nsin * SINE_FIELDS
    for m in range(nsin):
        c = col + m
        arg = rows[i, c + 2 * nsin] * t + rows[i, c + 3 * nsin]
        val = val + rows[i, c] * np.sin(arg)
        rate = rate + rows[i, c + nsin] * np.cos(arg)
    col = base + HEADER + 3 * nsin * SINE_FIELDS + j * nchirp * CHIRP_FIELDS
    for m in range(nchirp):
        c = col + m * CHIRP_FIELDS
        growth = np.exp(rows[i, c + 2] * t)
        arg = rows[i, c + 3] * (growth - 1.0)
        val = val + rows[i, c] * np.sin(arg)
        rate = rate + rows[i, c + 1] * growth * np.cos(arg)
    if nknots > 0:
        col = base + HEADER + 3 * (nsin * SINE_FIELDS + nchirp * CHIRP_FIELDS) + j * nknots * KNOT_FIELDS
        lo = 0 * nknots
        for b in range(nbits):
            probe = lo + (nknots >> (b + 1))
            lo = select(rows[i, col + probe * KNOT_FIELDS] <= t, probe, lo)
        c = col + lo * KNOT_FIELDS
        tm = rows[i, c]
        slope = rows[i, c + 2]
        val = val + rows[i, c + 1] + slope * np.maximum(t - tm, 0.0)
        rate = rate + select(t >= tm, slope, 0.0)
    return val, rate


@jitable
def reference_at(i, rows, base, t):
    """Reference angles ``(r0, r1, r2)`` [rad] and Euler-angle rates ``(d0, d1, d2)`` [rad/s] at time ``t`` [s]
    of the packed reference ``rows[i, base : base + W]`` (rows made by :meth:`ReferenceConfig.sample_row`).

    ``i`` is an int or an int index array (then every row of ``i`` must share one layout, i.e. come from one
    config and episode length), ``t`` a float or an array like ``i``."""
    nsin = _count(rows[i, base + H_SINES])
    nchirp = _count(rows[i, base + H_CHIRPS])
    nknots = _count(rows[i, base + H_KNOTS])
    nbits = _count(rows[i, base + H_BITS])
    r0, d0 = _reference_axis(i, rows, base, t, 0, nsin, nchirp, nknots, nbits)
    r1, d1 = _reference_axis(i, rows, base, t, 1, nsin, nchirp, nknots, nbits)
    r2, d2 = _reference_axis(i, rows, base, t, 2, nsin, nchirp, nknots, nbits)
    return (r0, r1, r2), (d0, d1, d2)


def evaluate_rows(rows: np.ndarray, t: np.ndarray | float) -> tuple[np.ndarray, np.ndarray]:
    """Reference angles [rad] and Euler-angle rates [rad/s], each (N, 3), of packed rows (N, W) at times ``t`` [s]
    (scalar or (N,)): the numpy form of :func:`reference_at`. The rows must share one layout (ValueError if not)."""
    rows = np.ascontiguousarray(rows, dtype=np.float64)
    if rows.ndim != 2 or rows.shape[1] < HEADER:
        raise ValueError(f"rows must have shape (N, W) with W >= {HEADER}, got {rows.shape}")
    layout = rows[:, [H_WIDTH, H_SINES, H_CHIRPS, H_KNOTS, H_BITS]]
    if np.any(layout != layout[:1]):
        raise ValueError("rows must share one layout (the same header counts)")
    i = np.arange(rows.shape[0])
    t = np.broadcast_to(np.asarray(t, dtype=float), i.shape)
    angles, rates = reference_at(i, rows, 0, t)
    return np.stack(angles, axis=1), np.stack(rates, axis=1)
