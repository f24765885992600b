#!/usr/bin/env python3
"""Prints the slowest tests of a nextest run from its JUnit report (default: the ten slowest),
and the tests that passed only on a retry (flaky) or failed."""
import sys
import xml.etree.ElementTree as ET

path = sys.argv[1]
count = int(sys.argv[2]) if len(sys.argv) > 2 else 10
cases = []
for case in ET.parse(path).getroot().iter("testcase"):
    name = f"{case.get('classname')} {case.get('name')}"
    flaky = case.find("flakyFailure") is not None or case.find("rerunFailure") is not None
    failed = case.find("failure") is not None or case.find("error") is not None
    cases.append((float(case.get("time") or 0.0), name, flaky, failed))
total = sum(t for t, *_ in cases)
print(f"\n{len(cases)} tests, {total:.0f} s of test time; the {min(count, len(cases))} slowest:")
for t, name, _, _ in sorted(cases, reverse=True)[:count]:
    print(f"  {t:8.1f} s  {name}")
for label, which in (("flaky (passed on a retry)", 2), ("failed", 3)):
    named = [c[1] for c in cases if c[which]]
    if named:
        print(f"{label}: " + ", ".join(named))
