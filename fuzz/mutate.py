"""A seeded byte mutator: valid inputs changed the ways a radio, a cable or a person changes them.

Every input comes from one ``random.Random`` passed in, so a run with the same
seed makes the same inputs (a failure replays from its seed and index).
"""

import random

# values that broke or nearly broke parsers before (lengths, signs, sentinels)
INTERESTING = (b"\x00", b"\xff", b"\x7e", b"\x7d", b"\xfd", b"\xfe", b"\x80", b"\x7f",
               b"\x00\x00", b"\xff\xff", b"\x00\x80", b"\xff\x7f", b"\x00\x00\x00\x80",
               b"\xff\xff\xff\xff", b"\x00\x00\x80\x7f", b"\x00\x00\xc0\x7f")


def mutate(rng: random.Random, seeds, max_len=2048):
    """One input: a seed changed 1..8 times, a splice of two seeds, or plain random bytes."""
    roll = rng.random()
    if roll < 0.05:
        return bytes(rng.getrandbits(8) for _ in range(rng.randrange(0, 300)))
    data = bytearray(rng.choice(seeds))
    if roll < 0.15 and len(seeds) > 1:
        other = rng.choice(seeds)
        cut_a = rng.randrange(0, len(data) + 1)
        cut_b = rng.randrange(0, len(other) + 1)
        data = data[:cut_a] + other[cut_b:]
    for _ in range(rng.randrange(1, 9)):
        op = rng.randrange(9)
        n = len(data)
        if op == 0 and n:                                   # flip one bit
            i = rng.randrange(n)
            data[i] ^= 1 << rng.randrange(8)
        elif op == 1 and n:                                 # set a byte
            data[rng.randrange(n)] = rng.getrandbits(8)
        elif op == 2:                                       # insert bytes
            i = rng.randrange(n + 1)
            data[i:i] = bytes(rng.getrandbits(8) for _ in range(rng.randrange(1, 8)))
        elif op == 3 and n:                                 # delete a run
            i = rng.randrange(n)
            del data[i:i + rng.randrange(1, 16)]
        elif op == 4 and n:                                 # truncate
            del data[rng.randrange(n):]
        elif op == 5 and n:                                 # an interesting value over some bytes
            v = rng.choice(INTERESTING)
            i = rng.randrange(n)
            data[i:i + len(v)] = v
        elif op == 6 and n:                                 # duplicate a run
            i = rng.randrange(n)
            data[i:i] = data[i:i + rng.randrange(1, 32)]
        elif op == 7 and n > 1:                             # swap two bytes
            i, j = rng.randrange(n), rng.randrange(n)
            data[i], data[j] = data[j], data[i]
        elif op == 8 and n:                                 # repeat the whole input
            data = data * rng.randrange(2, 4)
    return bytes(data[:max_len])
