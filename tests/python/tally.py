"""Counting checks for the cross-check scripts: each check passes or fails, failures are
printed (the first `limit` of them), and the script ends with 'P passed, F failed'."""
import sys


class Tally:
    def __init__(self, limit=50):
        self.passed = self.failed = 0
        self.limit = limit

    def __call__(self, cond, what):
        if cond:
            self.passed += 1
        else:
            self.failed += 1
            if self.failed <= self.limit:
                print(f"FAIL: {what}", file=sys.stderr)

    def finish(self, label):
        """Prints '<label>; P passed, F failed' and exits non-zero on any failure."""
        print(f"{label}; {self.passed} passed, {self.failed} failed")
        sys.exit(1 if self.failed else 0)
