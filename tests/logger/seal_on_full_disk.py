"""Run inside a private mount namespace with a small tmpfs at ``argv[1]`` (see
``test_logger_output.py``): a recording whose last complete chunk ends exactly on a page
boundary, the rest of the tmpfs filled, then a write that fails with ENOSPC.

Prints one JSON line: the chunk ends, the messages of each chunk (their ``i``), the
``DiskFullError`` message; the sealed file is copied to ``argv[2]``.
"""

from __future__ import annotations

import base64
import json
import os
import random
import shutil
import sys
from pathlib import Path

from logger.output import DiskFullError, RecordingOutput
from vehicle.recording import RecordingMetadata

PAGE = os.sysconf("SC_PAGE_SIZE")  # tmpfs allocates whole pages


def _message(i: int, pad: int) -> tuple[int, int, bytes]:
    text = base64.b64encode(random.Random(i).randbytes(pad)).decode()  # hardly compressible
    t_ns = 1_000_000_000 + i * 1_000_000
    return t_ns, t_ns, json.dumps({"i": i, "pad": text}).encode()


def _groups(pads: tuple[int, int]) -> list[list[tuple[int, int, bytes]]]:
    """Three chunks; the second's and the last's sizes set by ``pads``."""
    return [[_message(i, 40) for i in range(0, 20)],
            [_message(i, 40) for i in range(20, 39)] + [_message(39, pads[0])],
            [_message(i, 40) for i in range(40, 45)] + [_message(45, pads[1])]]


def _write(path: Path, pads: tuple[int, int]) -> tuple[RecordingOutput, list[int]]:
    """The recording through trasse's output; the ends of its header and of each chunk (the
    file's size after each flush)."""
    out = RecordingOutput(path, lambda _i: RecordingMetadata(host="h", software_version="v"),
                          replace=True)
    out.open_next(1_000_000_000)
    ends = [path.stat().st_size]
    for group in _groups(pads):
        out.write_signal_rows("bus", group)
        out.flush()
        ends.append(path.stat().st_size)
    return out, ends


def _pads_for_page_end(scratch: Path) -> tuple[int, int]:
    """Paddings that end the last chunk (more than a page) on a page boundary. The sizes are
    the same every run, so they are found on a scratch file and the tmpfs arranged around
    them."""
    for pad in range(3000, 3000 + 2 * PAGE):
        out, ends = _write(scratch, (100, pad))
        out.close()
        if ends[-1] % PAGE == 0:
            return 100, pad
    raise SystemExit("no padding ends the last chunk on a page boundary")


def main() -> None:
    small, copy_to = Path(sys.argv[1]), Path(sys.argv[2])
    pads = _pads_for_page_end(copy_to.with_name("scratch.mcap"))
    target = small / "x.mcap"
    out, ends = _write(target, pads)
    with open(small / "filler", "wb", buffering=0) as filler:  # the rest of the file system
        for size in (PAGE, 1):
            try:
                while True:
                    filler.write(b"\0" * size)
            except OSError:
                pass
    message = ""
    try:
        out.write_signal_rows("bus", [_message(i, 400) for i in range(51, 60)])
        out.flush()
    except DiskFullError as exc:
        message = str(exc)
    shutil.copyfile(target, copy_to)
    print(json.dumps({"ends": ends, "message": message,
                      "groups": [[json.loads(m[2])["i"] for m in g] for g in _groups(pads)]}))


if __name__ == "__main__":
    main()
