"""Child process of the crash test: a tiny sorting run that prints each pick as the recorder
syncs it, then stalls in the middle of pick `stall_at` (the cup moving) until it is killed."""

import sys
import time

from spectralgrasp.records.tests._cellrun import GridScanner, tiny_run


def main(path: str, stall_at: int) -> None:
    from spectralgrasp.records import writer

    orig = writer.RunRecorder.on_pick

    def on_pick(self, rec):
        orig(self, rec)  # written and fsynced
        print(f"PICK {rec.cycle} {rec.target_sample}", flush=True)

    writer.RunRecorder.on_pick = on_pick
    state = {"picks": 0, "steps": 0}

    def hook(raw):
        step = raw.control_step

        def control_step():
            step()
            if raw.suction_on:
                state["steps"] += 1
                if state["picks"] == stall_at and state["steps"] > 30:
                    print("MID_PICK", flush=True)
                    time.sleep(600)

        raw.control_step = control_step
        off = raw.set_suction

        def set_suction(on):
            if not on and raw.suction_on:
                state["picks"] += 1
                state["steps"] = 0
            off(on)

        raw.set_suction = set_suction

    tiny_run(5, seed=3, record_path=path, scanner=GridScanner(), cell_hook=hook)


if __name__ == "__main__":
    main(sys.argv[1], int(sys.argv[2]))
