import argparse
import sys

from trustnav_core.bench import BENCHMARKS, add_arguments, run

parser = argparse.ArgumentParser(
    prog="python -m trustnav_core.bench",
    description="Benchmarks: " + "; ".join(f"{k}: {v[1]}" for k, v in sorted(BENCHMARKS.items())),
)
add_arguments(parser)
sys.exit(run(parser.parse_args()))
