"""Instrument emulator: the RLG and encoder pins made from integer kinematics, one update per tick.

The semantics are those of ``docs/twin.md`` section 1, the parameters
:class:`contract.emulator.EmulatorParams`; :mod:`sim.trajectory` evaluates the same state in
closed form. Conventions (the same for every input):

- Tick ``t`` counts clock cycles from the release of reset. An input value "at tick ``t``" is the
  one present during cycle ``t`` (sampled by the edge that ends it); the state "at tick ``t``" is
  what the registers and pins show during cycle ``t``. The state at tick 0 is the reset state.
- Table: ``theta[t+1] = theta[t] + omega[t]``; ``omega[t+1] = omega[t] + clip(target[t] -
  omega[t], -alpha, +alpha)`` with ``target[t]`` = ``+omega_max`` / ``-omega_max`` / 0 from
  ``bias_en``, ``bias_dir`` at tick ``t``. With a servo-ripple table ``ripple`` (``2**k``
  per-sector offsets, 2^-64 rev per tick) the target while enabled is ``+/-omega_max +
  ripple[sector(theta[t])]``, the sector being the top ``k`` bits of theta's fraction; omega then
  follows each sector's step at the same ``alpha`` (no ripple: exactly the table without it).
- RLG: ``rho[t+1] = rho[t] + omega[t] * rlg_cpr + rlg_rate[t]``, i.e. ``rho = theta * rlg_cpr +
  phi`` with ``phi[t+1] = phi[t] + rlg_rate[t]``. Position ``2 * (rho >> 65) + (rho mod 2**65 >=
  2**64 + quad_skew)`` (every odd count boundary shifted by ``quad_skew``).
- Platform: a rising edge of ``plat_step`` at tick ``t`` (high at ``t``, low at ``t - 1``) with
  ``plat_en`` high and ``plat_stall`` low adds ``+/-plat_step_inc`` (``plat_dir`` at tick ``t``)
  to ``pi``, so the encoder moves at tick ``t + 1``.
- Pins are registered from the next state, so during cycle ``t`` they show the levels of the
  state at tick ``t``; the observation outputs are the state registers themselves.

No wide multiplier: ``omega * rlg_cpr`` is kept in its own register, stepped by the constant
``alpha * rlg_cpr`` or loaded with ``target * rlg_cpr`` (constants, per sector with ripple) when
omega reaches its target.
Registers wrap (theta, rho, pi): the pins depend only on the low bits that survive.
"""

from amaranth import Module, Signal, Mux, Cat, signed
from amaranth.lib import wiring
from amaranth.lib.wiring import In, Out

from contract.emulator import ONE

__all__ = ["InstrumentEmulator", "POS_WIDTH"]

#: Width of the observation positions (counts, wrapping), bits.
POS_WIDTH = 32


def _wrap(value, width):
    """``value`` as a two's-complement ``width``-bit integer."""
    value &= (1 << width) - 1
    return value - (1 << width) if value >> (width - 1) else value


class InstrumentEmulator(wiring.Component):
    """RLG, bias-table encoder and platform encoder of the instrument, as pins.

    Ports
    -----
    bias_en, bias_dir : In(1)
        Bias motor enable and direction (1 = forward), from the instrument.
    plat_step, plat_dir, plat_en : In(1)
        Platform stepper: a step on each rising edge of ``plat_step`` while ``plat_en``.
    plat_stall : In(1)
        Ignore step pulses (a stalled motor; fault tests).
    rlg_rate : In(signed(rate_width))
        RLG input rate beyond the table's nominal share, 2^-64 count per tick, held.
    rlg_a, rlg_b, bias_a, bias_b, bias_z, plat_a, plat_b, plat_z : Out(1)
        The pins (registered).
    omega : Out(signed(64))
        Table velocity, 2^-64 rev per tick.
    theta_frac : Out(64)
        Table angle within the revolution, 2^-64 rev.
    bias_pos, rlg_pos, plat_pos : Out(signed(32))
        Encoder and RLG positions, counts, modulo 2**32 or the register's integer part
        (``theta_int_bits + bias_cpr_log2``, ``rho_int_bits``, ``pi_int_bits`` bits), whichever
        is smaller.
    """

    def __init__(self, *, params):
        """``params``: :class:`contract.emulator.EmulatorParams`."""
        self.params = params
        p = params
        # pin reset values: the levels of the initial state
        init = dict(zip(("bias_a", "bias_b", "bias_z"), p.bias_pins(p.theta0)))
        init.update(zip(("rlg_a", "rlg_b"), p.rlg_pins(p.rho0)))
        init.update(zip(("plat_a", "plat_b", "plat_z"), p.plat_pins(p.pi0)))
        super().__init__({
            "bias_en": In(1), "bias_dir": In(1),
            "plat_step": In(1), "plat_dir": In(1), "plat_en": In(1), "plat_stall": In(1),
            "rlg_rate": In(signed(params.rate_width)),
            **{name: Out(1, init=level) for name, level in init.items()},
            "omega": Out(signed(64)),
            "theta_frac": Out(64),
            "bias_pos": Out(signed(POS_WIDTH)),
            "rlg_pos": Out(signed(POS_WIDTH)),
            "plat_pos": Out(signed(POS_WIDTH)),
        })

    def elaborate(self, platform):
        p = self.params
        m = Module()
        kb, kp = p.bias_cpr_log2, p.plat_cpr_log2
        w_theta = 64 + p.theta_int_bits
        w_rho = 64 + p.rho_int_bits
        w_pi = 32 + p.pi_int_bits
        w_max = p.omega_max * p.rlg_cpr
        w_acc = p.alpha * p.rlg_cpr
        r_max = max((abs(x) for x in p.ripple), default=0)
        w_width = max(w_max + r_max * p.rlg_cpr, w_acc).bit_length() + 2

        theta = Signal(signed(w_theta), init=_wrap(p.theta0, w_theta))
        omega = Signal(signed(64))
        wrate = Signal(signed(w_width))              # omega * rlg_cpr
        rho = Signal(signed(w_rho), init=_wrap(p.rho0, w_rho))
        pi = Signal(signed(w_pi), init=_wrap(p.pi0, w_pi))
        step_prev = Signal()

        # --- table: omega toward its target by at most alpha per tick ---
        target = Signal(signed(64))
        w_target = Signal(signed(w_width))
        diff = Signal(signed(66))
        run = Mux(self.bias_dir, p.omega_max, -p.omega_max)
        w_run = Mux(self.bias_dir, w_max, -w_max)
        if p.ripple:
            # servo ripple: the offset of theta's sector, and that offset times rlg_cpr
            r_off = Signal(signed(64))
            w_off = Signal(signed(w_width))
            with m.Switch(theta[64 - p.ripple_log2:64]):
                for sector, off in enumerate(p.ripple):
                    with m.Case(sector):
                        m.d.comb += [r_off.eq(off), w_off.eq(off * p.rlg_cpr)]
            run, w_run = run + r_off, w_run + w_off
        m.d.comb += [
            target.eq(Mux(self.bias_en, run, 0)),
            w_target.eq(Mux(self.bias_en, w_run, 0)),
        ]
        speed_up, slow_down = Signal(), Signal()
        if p.ripple:
            m.d.comb += [diff.eq(target - omega),
                         speed_up.eq(diff > p.alpha), slow_down.eq(diff < -p.alpha)]
        else:
            # the same tests, ``target - omega > alpha`` and ``< -alpha``, as comparisons of
            # omega with each drive's constant target -/+ alpha side by side, the drive (a
            # register of the sequencer, late at a wide fan-out) picking the result last: one
            # carry chain from omega to omega's next value instead of a subtraction and a
            # comparison after the drive (the self-test board's critical path on the ECP5)
            def pick(test):
                return Mux(self.bias_en, Mux(self.bias_dir, test(p.omega_max), test(-p.omega_max)),
                           test(0))
            m.d.comb += [speed_up.eq(pick(lambda t: omega < t - p.alpha)),
                         slow_down.eq(pick(lambda t: omega > t + p.alpha))]
        with m.If(speed_up):
            m.d.sync += [omega.eq(omega + p.alpha), wrate.eq(wrate + w_acc)]
        with m.Elif(slow_down):
            m.d.sync += [omega.eq(omega - p.alpha), wrate.eq(wrate - w_acc)]
        with m.Else():
            m.d.sync += [omega.eq(target), wrate.eq(w_target)]

        theta_next = Signal(signed(w_theta))
        rho_next = Signal(signed(w_rho))
        pi_next = Signal(signed(w_pi))
        stepping = Signal()
        m.d.comb += [
            theta_next.eq(theta + omega),
            rho_next.eq(rho + wrate + self.rlg_rate),
            stepping.eq(self.plat_step & ~step_prev & self.plat_en & ~self.plat_stall),
            pi_next.eq(pi + Mux(stepping, Mux(self.plat_dir, p.plat_step_inc, -p.plat_step_inc), 0)),
        ]
        m.d.sync += [theta.eq(theta_next), rho.eq(rho_next), pi.eq(pi_next),
                     step_prev.eq(self.plat_step)]

        # --- pins, registered from the next state (reset values: the initial state's) ---
        def quad(u, a_pin, b_pin):
            # u: the position's two low bits; A = u in (1, 2), B = u in (2, 3)
            m.d.sync += [a_pin.eq(u[0] ^ u[1]), b_pin.eq(u[1])]

        bpos = theta_next[64 - kb:]
        quad(bpos[:2], self.bias_a, self.bias_b)
        m.d.sync += self.bias_z.eq(bpos[:kb] == p.bias_index_pos)

        odd = Signal()
        m.d.comb += odd.eq(rho_next[:65] >= ONE + p.quad_skew)
        quad(Cat(odd, rho_next[65]), self.rlg_a, self.rlg_b)

        ppos = pi_next[32:]
        quad(ppos[:2], self.plat_a, self.plat_b)
        m.d.sync += self.plat_z.eq(ppos[:kp] == p.plat_index_pos)

        # --- observation: the state registers (positions wrap to the registers' widths) ---
        rho_odd = Signal()
        m.d.comb += [
            rho_odd.eq(rho[:65] >= ONE + p.quad_skew),
            self.omega.eq(omega),
            self.theta_frac.eq(theta[:64]),
            self.bias_pos.eq(theta.shift_right(64 - kb)),
            self.rlg_pos.eq((rho.shift_right(65) << 1) | rho_odd),
            self.plat_pos.eq(pi.shift_right(32)),
        ]
        return m
