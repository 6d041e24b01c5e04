"""ddmp.accel.build: one load per source and process, a clear line where it fails, a switch that builds nothing."""
from ddmp.accel import build


def test_a_failed_build_is_said_once_and_remembered(tmp_path, monkeypatch, capsys):
    source = tmp_path / "broken.cpp"
    source.write_text("this is not C++\n")
    monkeypatch.setenv("DDMP_CACHE", str(tmp_path / "cache"))
    monkeypatch.setenv("CXX", "false")
    monkeypatch.setattr(build, "_LOADED", {})
    why = build.load_once(source, "test kernel", "torch instead")
    assert why is not None and why.startswith("it did not build or load (false failed")
    assert f"ddmp: torch instead: {why}" in capsys.readouterr().err
    monkeypatch.setenv("CXX", "c++")                     # not built again: the answer is remembered
    assert build.load_once(source, "test kernel", "torch instead") == why
    assert capsys.readouterr().err == ""
    assert not list((tmp_path / "cache").glob("*.so*"))   # nothing half-written


def test_the_switch_builds_nothing_and_is_asked_every_time(tmp_path, monkeypatch):
    source = tmp_path / "never.cpp"
    source.write_text("int f() { return 1; }\n")
    monkeypatch.setenv("DDMP_CACHE", str(tmp_path / "cache"))
    monkeypatch.setattr(build, "_LOADED", {})
    monkeypatch.setenv("DDMP_SOME_SWITCH", "0")
    assert build.load_once(source, "test kernel", "torch instead", switch="DDMP_SOME_SWITCH") == "DDMP_SOME_SWITCH=0"
    assert build._LOADED == {} and not (tmp_path / "cache").exists()
    monkeypatch.setenv("CXX", "false")
    monkeypatch.delenv("DDMP_SOME_SWITCH")
    assert build.load_once(source, "test kernel", "torch instead", switch="DDMP_SOME_SWITCH") is not None
    assert str(source) in build._LOADED
