"""The result of a find as ``nf-host`` reports it (a dict in SI, :mod:`host.output` formats it):
azimuth and headings with their 1σ, the rates of the positions, the noise model's summary, the
coarse find's positions, the live 1σ, the durations and a one-line summary of what the find did.
"""

import math

import numpy as np

_TWO_PI = 2 * math.pi


def _result(sol, ests, angles, session, *, coarse=None, board_seconds=None, dwells=None,
            samples=None, live=None, coarse_estimates=None, gateware=None, homing=None):
    """The result dict of a find (``homing``: its :class:`host.homing.Homing`, or None)."""
    clock = session.clock_hz
    res = {
        "azimuth": sol.azimuth,
        "azimuth_sigma": sol.sigma_azimuth,
        "headings": [{"position": i + 1, "platform_angle": angles[i], "heading": sol.headings[i],
                      "sigma": sol.sigma_azimuth} for i in range(2)],
        "estimator": ests[0].method,
        "samples_used": [e.used for e in ests],
        "samples_left_out": [e.left_out for e in ests],
        "left_out_reasons": [", ".join(f"{k} {v}" for k, v in e.left_out_reasons.items())
                             or "none" for e in ests],
        "rates": [e.rate for e in ests],
        "rate_sigmas": [e.sigma for e in ests],
        "gyro_bias": sol.bias,
        "latitude": session.latitude,
        "turns_each_way": session.inst.turns,
        "noise": _noise_summary(ests[0], session.inst, clock),
    }
    if dwells is not None:
        res["cycles_per_position"] = [d.cycles for d in dwells]
        if clock:           # [first, last] record of each fine dwell, board s
            res["dwell_board_time"] = [[int(d.records["t_mark"][0]) / clock,
                                        int(d.records["t_mark"][-1]) / clock] for d in dwells]
    if samples is not None:
        res["revolutions_per_position"] = [int(np.count_nonzero(x.s)) for x in samples]
    if clock:
        res["position_duration"] = [e.duration / clock for e in ests]
    if live is not None and live.at_cycles:
        res["live_sigma"] = list(live.at_cycles)
        if live.target is not None:
            res["target_sigma"] = live.target
    if coarse is not None:
        res["coarse_azimuth"] = coarse.azimuth
        if coarse_estimates is not None:
            res["coarse_positions"] = [
                {"position": i + 1, "platform_angle": coarse.angles[i], "rate": e.rate,
                 "rate_sigma": e.sigma, "duration": e.duration / clock if clock else None}
                for i, e in enumerate(coarse_estimates)]
    if board_seconds is not None:
        res["find_duration"] = board_seconds
    if homing is not None:
        res["homing"] = homing.to_dict()
    res["summary"] = _summary(res, coarse)
    if session.truth:
        res["true_azimuth"] = session.truth["true_azimuth"]
        err = (sol.azimuth - session.truth["true_azimuth"] + math.pi) % _TWO_PI - math.pi
        res["error_angle"] = err
        if session.truth.get("selftest"):       # a self-test board: its verdict (host.selftest)
            from .selftest import verdict
            res["selftest"] = verdict(azimuth=sol.azimuth, sigma=sol.sigma_azimuth,
                                      bias=sol.bias, clock_hz=clock)
    if gateware:            # the board's accumulator against the host's sums (issue 16)
        from .gateware_check import fault_text
        res["gateware_check"] = [dict(c) for c in gateware]
        fault = fault_text(gateware)
        if fault:
            res["gateware_fault"] = fault
    return res


def _summary(res, coarse):
    """What the find did, in one line (platform angles in degrees, times in board seconds)."""
    parts = []
    if coarse is not None:
        times = [p["duration"] for p in res.get("coarse_positions", ()) if p.get("duration")]
        parts.append(f"coarse find at {len(coarse.angles)} positions"
                     + (f" ({sum(times):.0f} s of dwell)" if times else ""))
    angles = " and ".join(f"{math.degrees(h['platform_angle']) % 360:.2f}°" for h in res["headings"])
    fine = f"fine find at platform {angles}"
    revs, secs = res.get("revolutions_per_position"), res.get("position_duration")
    if revs and secs:
        fine += (f": {revs[0]} and {revs[1]} revolutions ({secs[0]:.0f} s and {secs[1]:.0f} s) "
                 f"at {res['turns_each_way']} turns each way")
    parts.append(fine)
    text = ", then ".join(parts)
    if res.get("find_duration") is not None:
        text += f"; {res['find_duration']:.0f} s in all"
    return text


def _noise_summary(e, inst, clock_hz):
    """Where the 1σ comes from: the noise model's angle random walk (°/√h) and the 1σ of a
    reversal's lock-in step (RLG counts), measured on the find's dwells or calibrated (``--arw``)."""
    n = e.noise
    out = {"source": "calibration (--arw)" if inst.arw else "measured on the find's dwells"}
    if n is not None and clock_hz:
        out["random_walk_deg_per_sqrt_h"] = math.degrees(n.random_walk(q=inst.q,
                                                                       clock_hz=clock_hz)) * 60
        out["reversal_step_counts"] = math.sqrt(n.rev_var)   # 1σ, RLG counts
    return out
