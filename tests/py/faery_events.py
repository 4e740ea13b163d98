"""faery peer for the event-format cross-checks (run by tests/events_faery.rs).

Usage:
  faery_events.py write TRUTH.bin WIDTH HEIGHT OUTDIR
      Reads the known events (13-byte records: t u64 µs, x u16, y u16, on u8, little-endian), and writes
      them with faery as OUTDIR/faery_evt2.raw, faery_evt3.raw, faery_none.aedat4, faery_lz4.aedat4 and
      faery_zstd.aedat4 (EVT files with absolute times: zero_t0=False), and faery_evt3_t0.raw (zero_t0=True:
      the first time in a `% t0` header line).
  faery_events.py read FILE OUT.bin [WIDTH HEIGHT]
      Decodes FILE (EVT 2.0 / 3.0 or AEDAT 4) with faery and writes its events as 13-byte records.
"""

import pathlib
import sys

import faery
import numpy

RECORD = numpy.dtype([("t", "<u8"), ("x", "<u2"), ("y", "<u2"), ("on", "u1")])


def to_faery(records: numpy.ndarray) -> numpy.ndarray:
    events = numpy.zeros(len(records), dtype=faery.EVENTS_DTYPE)
    events["t"] = records["t"]
    events["x"] = records["x"]
    events["y"] = records["y"]
    events["on"] = records["on"] != 0
    return events


def write(truth: str, width: int, height: int, outdir: str) -> None:
    out = pathlib.Path(outdir)
    events = to_faery(numpy.fromfile(truth, dtype=RECORD))
    for version in ("evt2", "evt3"):
        with faery.evt.Encoder(
            path=out / f"faery_{version}.raw",
            version=version,
            zero_t0=False,
            dimensions=(width, height),
            enforce_monotonic=True,
        ) as encoder:
            # Several writes, as a streaming producer would.
            for chunk in numpy.array_split(events, 7):
                encoder.write({"events": chunk})
    # faery's zero_t0: times relative to the first, the offset in a `% t0` header line.
    with faery.evt.Encoder(
        path=out / "faery_evt3_t0.raw",
        version="evt3",
        zero_t0=True,
        dimensions=(width, height),
        enforce_monotonic=True,
    ) as encoder:
        encoder.write({"events": events})
    for name, compression in (
        ("none", None),
        ("lz4", faery.aedat.LZ4_DEFAULT),
        ("zstd", faery.aedat.ZSTD_DEFAULT),
    ):
        faery.events_stream_from_array(events, dimensions=(width, height)).to_file(
            out / f"faery_{name}.aedat4", compression=compression
        )


def read(path: str, out: str, dims) -> None:
    chunks = []
    if path.endswith(".aedat4"):
        with faery.aedat.Decoder(path) as decoder:
            for track, packet in decoder:
                if track.data_type == "events":
                    chunks.append(packet)
    else:
        with faery.evt.Decoder(path, dims, None) as decoder:
            for packet in decoder:
                if "events" in packet:
                    chunks.append(packet["events"])
    events = (
        numpy.concatenate(chunks) if chunks else numpy.zeros(0, dtype=faery.EVENTS_DTYPE)
    )
    records = numpy.zeros(len(events), dtype=RECORD)
    records["t"] = events["t"]
    records["x"] = events["x"]
    records["y"] = events["y"]
    records["on"] = events["on"]
    records.tofile(out)


if __name__ == "__main__":
    if sys.argv[1] == "write":
        write(sys.argv[2], int(sys.argv[3]), int(sys.argv[4]), sys.argv[5])
    elif sys.argv[1] == "read":
        dims = (int(sys.argv[4]), int(sys.argv[5])) if len(sys.argv) > 5 else None
        read(sys.argv[2], sys.argv[3], dims)
    else:
        sys.exit(f"unknown command {sys.argv[1]!r}")
