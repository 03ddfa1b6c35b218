"""The long fuzzing budget: tests/test_fuzz.py with every budget × SCALE and fresh (random) examples.

    python benchmarks/fuzz_readers.py            # scale 20 (≈ 10 000 mutated files)
    python benchmarks/fuzz_readers.py --scale 100

Prints pytest's summary; a failure shows hypothesis's falsifying example (the mutation that broke a reader).
"""

import argparse
import os
import pathlib
import subprocess
import sys

ROOT = pathlib.Path(__file__).resolve().parents[1]


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scale", type=int, default=20)
    args = ap.parse_args(argv)
    env = dict(os.environ, FITKIT_FUZZ_SCALE=str(args.scale))
    # -o filterwarnings=: a failing example's report must not die on a plugin's DeprecationWarning
    return subprocess.call([sys.executable, "-m", "pytest", "-q", "-n0", "-o", "filterwarnings=",
                            str(ROOT / "tests" / "test_fuzz.py")], cwd=ROOT, env=env)


if __name__ == "__main__":
    sys.exit(main())
