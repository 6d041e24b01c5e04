"""tests/cpu_times.py, the ``--cpu-times`` report, on a two-test suite of its own."""
pytest_plugins = ["pytester"]


def test_cpu_times_lists_each_test_largest_first_with_its_subprocesses(pytester):
    pytester.makepyfile(test_two="""
        import subprocess, sys, time

        def test_idle():
            time.sleep(0.3)                       # wall time, no CPU

        def test_busy_child():
            subprocess.run([sys.executable, "-c", "import time\\nt = time.process_time()\\n"
                            "while time.process_time() - t < 0.4: pass"], check=True)
    """)
    out = pytester.path / "times.txt"
    result = pytester.runpytest_inprocess("-p", "cpu_times", "--cpu-times", str(out))
    result.assert_outcomes(passed=2)
    head, first, second = out.read_text().splitlines()
    assert head.endswith("s of CPU in 2 tests")
    assert first.endswith("test_two.py::test_busy_child") and second.endswith("test_two.py::test_idle")
    assert float(first.split()[0]) >= 0.4 > 0.2 > float(second.split()[0])
