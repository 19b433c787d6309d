"""From a preset to a running twin: emulator and core parameters, physics models, the board.

:func:`build_setup` turns a :class:`sim.preset.Preset` into the integers of the emulator
(:class:`contract.emulator.EmulatorParams`, docs/twin.md §1) and the physics objects the instrument
model calls; :func:`make_board` gives a :class:`sim.board.SimBoard` ready to be served or used
in-process; :func:`board_from_options` is what ``nf-host sim-board`` and ``--sim`` call.
"""

import math
from bisect import bisect_left
from dataclasses import dataclass, field

import numpy as np

from contract.emulator import EmulatorParams, ONE, PLAT_ONE
from contract.params import CoreParams
from contract.protocol import PROTOCOL_VERSION
from contract.registers import REGISTERS, BoardFlag
from .fast_core import FastCore
from .physics.platform import PlatformModel
from .physics.rlg import RlgModel
from .physics.table import ripple_sector_rates
from .preset import load_preset
from .trajectory import TableTrajectory, RlgTrajectory, PlatformTrajectory

__all__ = ["TwinSetup", "RateSchedule", "build_setup", "replay_setup", "make_board",
           "board_from_options", "ripple_offsets", "SIM_BUILD_HASH"]

#: BUILD_HASH the simulated board reports ("twin" in ASCII, then zeros).
SIM_BUILD_HASH = 0x6E_69_77_74


def _log2_exact(n, what):
    k = int(n).bit_length() - 1
    if n < 1 or 1 << k != n:
        raise ValueError(f"{what} must be a power of two, not {n}")
    return k


def ripple_offsets(table, *, clock_hz):
    """The emulator's servo-ripple table (:attr:`contract.emulator.EmulatorParams.ripple`, 2^-64 rev
    per tick per sector) of :class:`sim.physics.table.TableParams` ``table`` at ``clock_hz``:
    each sector's mean ripple (:func:`sim.physics.table.ripple_sector_rates`); empty when the
    amplitude is 0."""
    if table.ripple_amplitude == 0:
        return ()
    scale = ONE / (2 * math.pi * clock_hz)
    return tuple(round(float(r) * scale) for r in ripple_sector_rates(table))


class RateSchedule:
    """A given RLG input-rate schedule: ``changes`` ``[(tick, r)]``, ``rlg_rate`` = ``r``
    (2^-64 count per tick) from cycle ``tick`` on, ticks increasing; 0 before the first."""

    def __init__(self, changes):
        self.ticks = [int(t) for t, _ in changes]
        self.values = [int(r) for _, r in changes]
        if any(b <= a for a, b in zip(self.ticks, self.ticks[1:])):
            raise ValueError("rate changes must be at increasing ticks")

    def rates(self, t0, t1):
        """The changes ``(tick, r)`` at ticks in ``[t0, t1)``."""
        lo, hi = bisect_left(self.ticks, t0), bisect_left(self.ticks, t1)
        return list(zip(self.ticks[lo:hi], self.values[lo:hi]))


@dataclass
class TwinSetup:
    """Everything the instrument model needs, derived from one preset and seed.

    ``schedule`` (a :class:`RateSchedule`), when given, replaces the physics as the source of
    the RLG input rate (``gyro``, ``platform`` and ``preset`` are then not used)."""
    preset: object
    seed: int
    clock_hz: int
    emulator: EmulatorParams
    core: CoreParams
    gyro: RlgModel
    platform: PlatformModel
    q_rad: float
    physics_ticks: int
    step_width: int = 100
    fast_moves: bool = True
    ident: dict = field(default_factory=dict)
    move_ends: list = field(default_factory=list)
    schedule: object = None

    def make_trajectories(self):
        table = TableTrajectory(self.emulator)
        rlg = RlgTrajectory(self.emulator, table)
        plat = PlatformTrajectory(self.emulator)
        fast = FastCore(self.core, bias_cpr=1 << self.emulator.bias_cpr_log2, mark_pos=0)
        return table, rlg, plat, fast

    @property
    def plat_counts_per_rev(self):
        return 1 << self.emulator.plat_cpr_log2

    def input_rate(self, plat, ticks, clock_hz):
        """True input rate (rad/s) about the sensitive axis at the given ticks (numpy array)."""
        t = np.asarray(ticks, dtype=np.float64) / clock_hz
        pis = np.array([plat.pi(int(k)) for k in ticks], dtype=np.float64)
        # the platform angle from its index (the instrument's zero, the core's count 0 once homed)
        angle = (pis / PLAT_ONE - self.emulator.plat_index_pos) * (2 * math.pi
                                                                    / self.plat_counts_per_rev)
        heading = self.platform.heading(t, angle, self.move_ends)
        return np.array([self.preset.site.earth_rate(h) for h in np.atleast_1d(heading)])

    def true_zero_azimuth(self):
        """The true azimuth of the platform's zero (its index: the core's count 0 once homed), rad."""
        return self.preset.site.zero_azimuth


def build_setup(preset="paper", *, seed=None, overrides=None, fast_moves=True):
    """A :class:`TwinSetup` for preset ``preset`` (name, path or :class:`sim.preset.Preset`)."""
    if isinstance(preset, str) or hasattr(preset, "__fspath__"):
        preset = load_preset(preset, overrides)
    b, r, tb, pl = preset.board, preset.rlg, preset.table, preset.platform
    seed = b.seed if seed is None else int(seed)
    clock = int(b.clock_hz)
    rev_per_tick = 1.0 / (2 * math.pi) / clock
    steps_per_rev = pl.steps_per_rev
    inc = round(PLAT_ONE * pl.counts_per_rev / steps_per_rev)
    if inc > PLAT_ONE:
        raise ValueError(f"platform: {pl.counts_per_rev} encoder counts per revolution need at "
                         f"least as many steps, not {steps_per_rev:g}")
    rng = np.random.default_rng(seed)
    em = EmulatorParams(
        rlg_cpr=round(2 * math.pi / r.pulse_equivalent),
        bias_cpr_log2=_log2_exact(tb.counts_per_rev, "table encoder counts per revolution"),
        bias_index_pos=tb.index_pos,
        omega_max=round(tb.rate * rev_per_tick * ONE),
        alpha=max(1, round(tb.accel * rev_per_tick / clock * ONE)),
        plat_step_inc=inc,
        plat_cpr_log2=pl.encoder_cpr_log2,
        plat_index_pos=pl.index_pos,
        quad_skew=round(r.quad_skew * ONE),
        theta0=int(rng.integers(0, 1 << 62)) << 2,
        phi0=0,
        # the middle of the power-on count, ``platform.start_angle`` from the index (the count
        # it falls in: the host takes a still platform at the middle of its count)
        pi0=(pl.index_pos + math.floor(pl.start_counts)) * PLAT_ONE + PLAT_ONE // 2,
        ripple=ripple_offsets(tb, clock_hz=clock),
    )
    ident = {
        "MAGIC": REGISTERS["MAGIC"].reset, "PROTOCOL_VERSION": PROTOCOL_VERSION,
        "GATEWARE_VERSION": REGISTERS["GATEWARE_VERSION"].reset, "BUILD_HASH": SIM_BUILD_HASH,
        "CLOCK_HZ": clock, "BOARD_FLAGS": int(BoardFlag.SIMULATED),
        "DECODER_ERRORS": 0, "PLAT_ERRORS": 0,
    }
    return TwinSetup(
        preset=preset, seed=seed, clock_hz=clock, emulator=em, core=CoreParams(),
        gyro=RlgModel(r, rng=rng), platform=PlatformModel(pl, zero_azimuth=preset.site.zero_azimuth),
        q_rad=2 * math.pi / em.rlg_cpr, physics_ticks=max(1, round(b.coarse_step * clock)),
        fast_moves=fast_moves, ident=ident)


def replay_setup(*, clock_hz, emulator, core, step_width, schedule, ident=None):
    """A :class:`TwinSetup` without physics: emulator (:class:`contract.emulator.EmulatorParams`)
    and core (:class:`contract.params.CoreParams`) parameters as built, the RLG input rate from
    ``schedule`` (:class:`RateSchedule`), platform moves stepped exactly (``fast_moves`` off).
    For replaying an RTL bench's inputs on the board model."""
    return TwinSetup(
        preset=None, seed=0, clock_hz=int(clock_hz), emulator=emulator, core=core, gyro=None,
        platform=None, q_rad=2 * math.pi / max(1, emulator.rlg_cpr), physics_ticks=1,
        step_width=step_width, fast_moves=False, ident=dict(ident or {}), schedule=schedule)


def make_board(preset="paper", *, seed=None, overrides=None, fast_moves=True, idle_limit=0.25):
    """A :class:`sim.board.SimBoard` of a fresh twin."""
    from .board import SimBoard
    from .instrument_model import InstrumentModel
    setup = build_setup(preset, seed=seed, overrides=overrides, fast_moves=fast_moves)
    return SimBoard(InstrumentModel(setup), idle_limit=idle_limit)


def board_from_options(*, preset=None, seed=None, settings=None, latitude=None, heading=None,
                       **_ignored):
    """The board ``nf-host sim-board`` serves: preset name or path (default "paper"), seed,
    ``--set`` overrides (``{"rlg.arw": "2e-4"}`` or ``["rlg.arw=2e-4"]``, preset units), optional
    latitude and true azimuth of the platform zero (rad, as the CLI gives them)."""
    overrides = {}
    if isinstance(settings, dict):
        overrides.update(settings)
    else:
        for item in settings or ():
            key, sep, value = str(item).partition("=")
            if not sep:
                raise ValueError(f"--set expects KEY=VALUE, not {item!r}")
            overrides[key.strip()] = value.strip()
    if latitude is not None:
        overrides["site.latitude"] = math.degrees(latitude)
    if heading is not None:
        overrides["site.zero_azimuth"] = math.degrees(heading)
    return make_board(preset or "paper", seed=seed, overrides=overrides)
