"""The bring-up record dump in Amaranth's simulator: bytes in encode_record's order, back to
back, with the consumer stalling at random."""

import random

from amaranth.sim import Simulator

from contract.record import RECORD_BYTES, encode_record, record_from_int
from hdl.record_dump import RecordDump


def test_dump_bytes_match_encode_record():
    rng = random.Random(5)
    values = [rng.getrandbits(8 * RECORD_BYTES) for _ in range(4)]
    dut = RecordDump()
    got = []

    async def source(ctx):
        for v in values:
            ctx.set(dut.records.payload.as_value(), v)
            ctx.set(dut.records.valid, 1)
            await ctx.tick().until(dut.records.ready)
        ctx.set(dut.records.valid, 0)

    async def sink(ctx):
        while len(got) < len(values) * RECORD_BYTES:
            ready = rng.random() < 0.7
            ctx.set(dut.bytes.ready, ready)
            _, _, valid, payload = await ctx.tick().sample(dut.bytes.valid, dut.bytes.payload)
            if valid and ready:
                got.append(payload)

    sim = Simulator(dut)
    sim.add_clock(1e-6)
    sim.add_testbench(source)
    sim.add_testbench(sink)
    sim.run_until(1e-3)
    expected = b"".join(encode_record(record_from_int(v)) for v in values)
    assert bytes(got) == expected
