"""Receives MAVLink 2 with pymavlink (its own parser and CRC check) and prints each decoded
message as one JSON line; ends with a line "DONE {json summary}".

Usage: mavlink_peer.py (--udp | --serial PATH) --count N [--timeout S]
"""
import argparse
import json
import time

from pymavlink.dialects.v20 import common as mavlink2

import wire_peer_io as io


def main():
    p = argparse.ArgumentParser()
    io.add_args(p)
    args = p.parse_args()
    src = io.Source(args)
    mav = mavlink2.MAVLink(None)
    mav.robust_parsing = True
    got, bad = 0, 0
    deadline = time.monotonic() + args.timeout
    for data in src.chunks(deadline):
        if data is None:
            continue
        msgs = mav.parse_buffer(data) or []
        for m in msgs:
            if m.get_type() == "BAD_DATA":
                bad += 1
                continue
            d = m.to_dict()
            d["_type"] = m.get_type()
            d["_id"] = m.get_msgId()
            d["_sys"] = m.get_srcSystem()
            d["_comp"] = m.get_srcComponent()
            d["_seq"] = m.get_seq()
            d["_stx"] = m.get_msgbuf()[0]
            print(json.dumps(io.jsonable(d)), flush=True)
            got += 1
        if got >= args.count:
            break
    print("DONE " + json.dumps({"messages": got, "bad": bad}), flush=True)


if __name__ == "__main__":
    main()
