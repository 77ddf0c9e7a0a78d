"""A python-can socketcand client in its own process, for the cross-process tests.

``python socketcand_peer.py echo PORT COUNT``: prints ``ready`` once connected, answers COUNT frames with
the same payload on ID + 1, then exits. ``python socketcand_peer.py ping PORT COUNT``: sends COUNT frames
on ID 0x100 (payload = sequence number), waits for each answer and prints a JSON summary.
"""

from __future__ import annotations

import json
import sys

import can


def main() -> int:
    mode, port, count = sys.argv[1], int(sys.argv[2]), int(sys.argv[3])
    bus = can.Bus(interface="socketcand", channel="can0", host="127.0.0.1", port=port, tcp_tune=True)
    try:
        if mode == "echo":
            print("ready", flush=True)
            for _ in range(count):
                msg = bus.recv(10)
                if msg is None:
                    return 1
                bus.send(can.Message(arbitration_id=msg.arbitration_id + 1, is_extended_id=False, data=msg.data))
            return 0
        answers = []
        for seq in range(count):
            bus.send(can.Message(arbitration_id=0x100, is_extended_id=False, data=seq.to_bytes(2, "big")))
            msg = bus.recv(10)
            answers.append(None if msg is None else [msg.arbitration_id, msg.data.hex()])
        print(json.dumps({"answers": answers}), flush=True)
        return 0
    finally:
        bus.shutdown()


if __name__ == "__main__":
    sys.exit(main())
