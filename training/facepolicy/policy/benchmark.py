"""Moved to facepolicy.evaluate.benchmark; this entry point stays for tests/bench until it calls that."""
from ..evaluate.benchmark import main

if __name__ == "__main__":
    raise SystemExit(main())
