"""How much of each reader of outside data the fuzz tests alone reach: runs
tests/test_fuzz_grammar.py, test_fuzz_readers.py and test_fuzz_devices.py (one process, Hypothesis's ci profile)
under coverage and requires 90% of each reader's lines and branches together (coverage's
percent_covered of the function). Prints the table as JSON; exit 1 if a reader falls short.

    python tests/fuzz_coverage.py        (.ci/run runs it after the suite)
"""

import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
#: (file, function) of each reader: what turns outside bytes into the loop's input.
READERS = [
    ("moca_drake/devices/mvnx.py", "read_mvnx"),
    ("moca_drake/devices/mvnx.py", "_floats"),
    ("moca_drake/devices/emg_csv.py", "read_emg_csv"),
    ("moca_drake/devices/camera/landmark_frames.py", "LoadLandmarks"),
    ("moca_drake/devices/mvn_stream.py", "MvnStreamReceiver.parse"),
    ("moca_drake/devices/trigno.py", "FrameAssembler.feed"),
    ("moca_drake/devices/trigno.py", "screen_frames"),
    ("moca_drake/devices/trigno.py", "CommandLink.read_reply"),
    ("moca_drake/devices/trigno.py", "CommandLink.ask"),
    ("moca_drake/devices/trigno.py", "sample_rate_of"),
    ("moca_drake/devices/lcm_robot.py", "DecodeSignal"),
    ("moca_drake/devices/lcm_robot.py", "DecodeArmStatus"),
    ("moca_drake/app/lcm_sim.py", "CheckTorqueCommand"),
]
REQUIRED = 90.0


def main() -> int:
    with tempfile.TemporaryDirectory() as directory:
        data, report = Path(directory) / ".coverage", Path(directory) / "coverage.json"
        env = dict(os.environ, COVERAGE_FILE=str(data), HYPOTHESIS_PROFILE=os.environ.get("HYPOTHESIS_PROFILE", "ci"))
        run = subprocess.run([sys.executable, "-m", "coverage", "run", "--branch", "--source=moca_drake.devices,moca_drake.app.lcm_sim",
                              "-m", "pytest", "-q", "-n0", "-p", "no:cacheprovider", "tests/test_fuzz_grammar.py",
                              "tests/test_fuzz_readers.py", "tests/test_fuzz_devices.py"], cwd=ROOT, env=env, capture_output=True, text=True)
        if run.returncode != 0:
            print(run.stdout[-3000:], run.stderr[-3000:], sep="\n", file=sys.stderr)
            print("fuzz_coverage: the fuzz tests failed", file=sys.stderr)
            return 1
        subprocess.run([sys.executable, "-m", "coverage", "json", "-q", "-o", str(report)], cwd=ROOT, env=env,
                       check=True)
        files = json.loads(report.read_text())["files"]
    table, short = [], []
    for file, function in READERS:
        summary = files[file]["functions"][function]["summary"]
        row = {"reader": f"{file}:{function}", "lines": f"{summary['covered_lines']}/{summary['num_statements']}",
               "branches": f"{summary['covered_branches']}/{summary['num_branches']}",
               "percent_covered": round(summary["percent_covered"], 1)}
        table.append(row)
        if summary["percent_covered"] < REQUIRED:
            short.append(row["reader"])
    print(json.dumps({"required_percent": REQUIRED, "readers": table}, indent=1))
    if short:
        print(f"fuzz_coverage: below {REQUIRED:g}%: {', '.join(short)}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
