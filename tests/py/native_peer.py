"""An independent decoder of PoseStreamer's native pose frame (DESIGN.md 4.2): 64 bytes,
little-endian, CRC-32 of bytes 0..60 (zlib.crc32) at offset 60. On UDP one frame per datagram; on
serial COBS-encoded frames each ended by 0x00 (decoded here with a COBS decoder of its own).

Prints one JSON line per frame, then "DONE {json summary}".
Usage: native_peer.py (--udp | --serial PATH) --count N [--timeout S]
"""
import argparse
import json
import struct
import time
import zlib

import wire_peer_io as io

LAYOUT = struct.Struct("<4sHHIQ3f4ffIII")
assert LAYOUT.size == 64


def cobs_decode(data):
    out = bytearray()
    i = 0
    while i < len(data):
        code = data[i]
        if code == 0:
            raise ValueError("zero byte inside a COBS block at %d" % i)
        end = i + code
        if end > len(data):
            raise ValueError("COBS block at %d runs past the end" % i)
        block = data[i + 1:end]
        if 0 in block:
            raise ValueError("zero byte inside a COBS block")
        out += block
        if code != 0xFF and end < len(data):
            out.append(0)
        i = end
    return bytes(out)


def decode_frame(raw):
    if len(raw) != 64:
        return {"error": "length %d" % len(raw)}
    (magic, version, flags, seq, t_us, px, py, pz, qw, qx, qy, qz, conf, latency, reserved,
     crc) = LAYOUT.unpack(raw)
    return {
        "magic": magic.decode("latin-1"),
        "version": version,
        "flags": flags,
        "sequence": seq,
        "t_us": t_us,
        "position": [px, py, pz],
        "quaternion": [qw, qx, qy, qz],
        "confidence": conf,
        "latency_us": latency,
        "reserved": reserved,
        "crc": crc,
        "crc_ok": zlib.crc32(raw[:60]) & 0xFFFFFFFF == crc,
    }


def main():
    p = argparse.ArgumentParser()
    io.add_args(p)
    args = p.parse_args()
    src = io.Source(args)
    got, bad = 0, 0
    pending = bytearray()
    deadline = time.monotonic() + args.timeout
    for data in src.chunks(deadline):
        if data is None:
            continue
        frames = []
        if args.udp:
            frames.append(data)
        else:
            pending += data
            while 0 in pending:
                k = pending.index(0)
                chunk, pending = bytes(pending[:k]), pending[k + 1:]
                if not chunk:
                    continue
                try:
                    frames.append(cobs_decode(chunk))
                except ValueError as e:
                    io.log("bad COBS:", e)
                    bad += 1
        for raw in frames:
            d = decode_frame(raw)
            if "error" in d or not d["crc_ok"]:
                bad += 1
            print(json.dumps(io.jsonable(d)), flush=True)
            got += 1
        if got >= args.count:
            break
    print("DONE " + json.dumps({"frames": got, "bad": bad}), flush=True)


if __name__ == "__main__":
    main()
