"""The command line as users run it: exit codes, output files, --json schemas, one-line errors.

Two ways in, the same entry point (``fitkit_cli.main.main``, the console script's target):

- ``run_process`` starts the installed ``fitkit`` command in a child process: its console-script entry point,
  the real ``sys.argv``, stdout and stderr as file descriptors (what a C library writes there included), the
  exit status. The tests whose subject is the process use it: version and help, usage errors, global options,
  quiet output, one whole fit with its exports, interrupts.
- ``run`` calls ``main(argv)`` in this process (stdout and stderr through ``capsys``, ``SystemExit`` read as the
  exit status): every other test, where the subject is what a command does with its files and arguments. A
  child process costs 2–4 s of imports per command before any work (JAX, equinox, reading the compiled
  programs back from the suite's cache); in-process the programs a command needs are already loaded.
  ``FITKIT_TEST_CLI=process`` sends those through a child process too.
"""

import json
import os
import shutil
import subprocess
import sys
import textwrap

import pytest

import fitkit
from fitkit_cli.main import main

from .helpers import ARTIFACTS, check_report_files, open_in_chromium

#: the installed command; without it (a source tree on PYTHONPATH, nothing installed) the same entry point
#: through the interpreter
_COMMAND = [shutil.which("fitkit")] if shutil.which("fitkit") else [sys.executable, "-m", "fitkit_cli.main"]
_EVERY_COMMAND_AS_CHILD = os.environ.get("FITKIT_TEST_CLI") == "process"


def run_process(capsys, *argv):
    """(exit status, stdout, stderr) of ``fitkit ARGV`` run as its own process."""
    proc = subprocess.run([*_COMMAND, *map(str, argv)], capture_output=True, text=True, timeout=900,
                          env=os.environ.copy(), stdin=subprocess.DEVNULL)
    return proc.returncode, proc.stdout, proc.stderr


def run(capsys, *argv):
    """(exit status, stdout, stderr) of ``fitkit ARGV``, in this process (see the module docstring)."""
    if _EVERY_COMMAND_AS_CHILD:
        return run_process(capsys, *argv)
    capsys.readouterr()  # what the test printed before is not the command's
    try:
        code = main([str(a) for a in argv])
    except SystemExit as exit_:  # argparse's --help, --version and usage errors
        code = exit_.code if isinstance(exit_.code, int) else (0 if exit_.code is None else 1)
    cap = capsys.readouterr()
    return code, cap.out, cap.err


class TestGlobal:
    def test_version(self, capsys):
        code, out, _ = run_process(capsys, "--version")
        assert code == 0 and out == f"fitkit {fitkit.__version__}\n"

    def test_help_lists_commands(self, capsys):
        code, out, _ = run_process(capsys, "--help")
        assert code == 0
        for cmd in ("albedo", "export"):
            assert cmd in out

    def test_help_choices_are_the_library_mappings(self, capsys):
        """The help texts name exactly the methods each library mapping holds (the CLI cannot import them)."""
        import fitkit
        from fitkit._fit._losses import LOSS_METHODS, ROBUST_METHODS
        from fitkit._fit._solvers import SOLVER_METHODS
        from fitkit._params import ENERGY_MODES
        from fitkit._approx._table_files import TARGET_LOBES
        from fitkit._scene.mitsuba_render import VARIANTS
        from fitkit._capture.engines import ENGINES
        from fitkit._capture.fit import WARM
        from fitkit._scene.select import METRICS
        from fitkit_cli._commands import CHOICES

        library = {"loss": LOSS_METHODS, "robust": [m for m in ROBUST_METHODS if m is not None],
                   "solver": SOLVER_METHODS, "energy": ENERGY_MODES, "metric": METRICS, "target": TARGET_LOBES,
                   "scene": fitkit.SCENES, "export": [*fitkit.export.FORMATS, "exr", "json"], "variant": VARIANTS,
                   "warm": WARM, "engine": ENGINES}
        from fitkit._door.paths import EXPORT_FORMATS, SOURCE_FORMATS  # the door's copy, read before JAX

        assert list(fitkit.export.FORMATS) == list(SOURCE_FORMATS)
        assert sorted(EXPORT_FORMATS) == sorted(library["export"])
        for family, names in CHOICES.items():
            assert sorted(names) == sorted(library[family]), family
        with pytest.raises(SystemExit):
            main(["fit", "--help"])
        text = " ".join(capsys.readouterr().out.split())
        assert " | ".join(CHOICES["loss"]) in text and " | ".join(CHOICES["solver"]) in text

    @pytest.mark.parametrize("cmd", ["albedo", "export"])
    def test_subcommand_help_has_example(self, capsys, cmd):
        code, out, _ = run_process(capsys, cmd, "--help")
        assert code == 0 and "Example:" in out

    def test_unknown_command_is_usage_error(self, capsys):
        code, out, err = run_process(capsys, "frobnicate")
        assert code == 1 and out == "" and "frobnicate" in err

    def test_no_command(self, capsys):
        code, _, err = run_process(capsys)
        assert code == 1 and "usage" in err.lower()


class TestAlbedo:
    def test_json_schema(self, capsys):
        code, out, _ = run(capsys, "albedo", "blinn(100)", "--theta", "0,45", "--json")
        assert code == 0
        doc = json.loads(out)
        assert set(doc) >= {"theta_deg", "albedo", "normal_albedo", "max_albedo", "max_theta_deg", "conserves_energy"}
        assert doc["albedo"][0] == pytest.approx(doc["normal_albedo"], rel=1e-9)
        assert doc["conserves_energy"] is True

    def test_human_text_on_stderr(self, capsys):
        code, out, err = run(capsys, "albedo", "ggx(0.3):fresnel(0.04)")
        assert code == 0 and out == ""
        assert "max albedo" in err

    @pytest.mark.parametrize("before", [True, False], ids=["before", "after"])
    def test_global_options_before_or_after_the_command(self, capsys, before):
        def call(opt, *argv):
            return run_process(capsys, opt, *argv) if before else run_process(capsys, *argv, opt)

        code, out, err = call("--json", "albedo", "lambert")
        assert code == 0 and json.loads(out)["conserves_energy"] is True and "max albedo" not in out
        code, out, err = call("-q", "albedo", "lambert")
        assert code == 0 and out == "" and err == ""
        code, _, err = call("-v", "albedo", "foo(1)")
        assert code == 1 and "Traceback" in err and "unknown lobe" in err

    def test_installed_command_takes_global_options_first(self, tmp_path):
        proc = subprocess.run([*_COMMAND, "--json", "-q", "albedo", "blinn(100)"], capture_output=True, text=True,
                              cwd=tmp_path, timeout=120)
        assert proc.returncode == 0 and proc.stderr == ""
        assert json.loads(proc.stdout)["max_albedo"] == pytest.approx(0.2369225229, rel=1e-9)

    @pytest.mark.parametrize("arg,needle", [("foo(1)", "unknown lobe"), ("blinn(-3)", "n=-3"),
                                            ("blinn(__import__('os'))", "expected a number")])
    def test_bad_lobe_one_line_exit_1(self, capsys, arg, needle):
        code, out, err = run(capsys, "albedo", arg)
        assert code == 1
        assert needle in err and len(err.strip().splitlines()) == 1

    def test_missing_model_file(self, capsys, tmp_path):
        code, _, err = run(capsys, "albedo", str(tmp_path / "nope.json"))
        assert code == 1 and "nope.json" in err and len(err.strip().splitlines()) == 1

    def test_bad_theta(self, capsys):
        code, _, err = run(capsys, "albedo", "lambert", "--theta", "0,95")
        assert code == 1 and "theta" in err


class TestExport:
    @pytest.mark.parametrize("ext", ["h", "glsl", "hlsl", "exr", "json"])
    def test_writes_each_format(self, capsys, tmp_path, ext):
        target = tmp_path / f"m.{ext}"
        code, out, _ = run(capsys, "export", "blinn(20)", "-o", str(target), "--json")
        assert code == 0 and target.is_file() and target.stat().st_size > 0
        assert json.loads(out)["output"] == str(target)

    def test_unwritable_output_leaves_nothing(self, capsys, tmp_path):
        target = tmp_path / "missing-dir" / "m.h"
        code, _, err = run(capsys, "export", "blinn(20)", "-o", str(target))
        assert code == 1 and "does not exist" in err
        assert not target.parent.exists()

    def test_bad_name_leaves_nothing(self, capsys, tmp_path):
        target = tmp_path / "m.h"
        code, _, err = run(capsys, "export", "blinn(20)", "-o", str(target), "--name", "9bad name")
        assert code == 1 and "name" in err
        assert list(tmp_path.iterdir()) == []

    def test_malformed_model_file(self, capsys, tmp_path):
        bad = tmp_path / "model.json"
        bad.write_text("{not json")
        code, _, err = run(capsys, "export", str(bad), "-o", str(tmp_path / "m.h"))
        assert code == 1 and "model.json" in err
        assert not (tmp_path / "m.h").exists()


@pytest.fixture(scope="module")
def campaign(tmp_path_factory):
    """A small synthetic campaign written by 'fitkit synth' (shared by the fit tests)."""
    path = tmp_path_factory.mktemp("synth") / "plastic.csv"
    assert main(["synth", "--material", "plastic", "--geometry", "inplane", "--noise", "mult:0.01",
                 "--seed", "3", "-o", str(path), "-q"]) == 0
    return path


class TestSynth:
    def test_same_seed_same_bytes(self, capsys, tmp_path, campaign):
        again = tmp_path / "again.csv"
        code, out, _ = run(capsys, "synth", "--material", "plastic", "--geometry", "inplane", "--noise",
                           "mult:0.01", "--seed", "3", "-o", str(again), "--json")
        assert code == 0 and json.loads(out)["n_samples"] > 100
        assert again.read_bytes() == campaign.read_bytes()

    def test_unknown_preset(self, capsys, tmp_path):
        code, _, err = run(capsys, "synth", "--material", "unobtainium", "-o", str(tmp_path / "x.csv"))
        assert code == 1 and "unobtainium" in err and not (tmp_path / "x.csv").exists()


class TestFit:
    def test_fit_export_json(self, capsys, tmp_path, campaign):
        model, header = tmp_path / "m.json", tmp_path / "m.h"
        code, out, err = run_process(capsys, "fit", str(campaign), "-m", "lambert+blinn", "-o", str(model),
                             "--export", f"c:{header}", "--json")
        assert code == 0, err
        doc = json.loads(out)
        assert doc["converged"] and doc["rel_rmse"] < 0.05
        assert all(a <= 1 + 1e-6 for a in doc["max_albedo"])
        assert model.is_file() and header.is_file()
        assert set(doc) >= {"spec", "loss", "rel_rmse", "max_albedo", "iterations", "wall_time", "outputs"}
        # the saved model is usable by the other commands
        code, _, _ = run(capsys, "albedo", str(model), "-q")
        assert code == 0

    def test_unknown_spec_writes_nothing(self, capsys, tmp_path, campaign):
        code, _, err = run(capsys, "fit", str(campaign), "-m", "lambert+frobnicate", "-o", str(tmp_path / "m.json"))
        assert code == 1 and "frobnicate" in err and len(err.strip().splitlines()) == 1  # checked before any work
        assert list(tmp_path.iterdir()) == []

    @pytest.mark.parametrize("extra, says", [(["--export", "c:/nope/x.h"], "/nope"),
                                             (["--export", "c:x.h", "--name", "a b"], "name="),
                                             (["--report", "/nope/report"], "/nope")])
    def test_bad_outputs_fail_before_the_fit_and_keep_the_old_model(self, capsys, tmp_path, campaign, extra, says):
        old = tmp_path / "old.json"
        old.write_text("old")
        code, _, err = run(capsys, "fit", str(campaign), "-m", "lambert+blinn", "-o", str(old), *extra)
        assert code == 1 and says in err
        assert old.read_text() == "old" and sorted(p.name for p in tmp_path.iterdir()) == ["old.json"]

    def test_interrupt_inside_an_import_exits_130(self, capsys, monkeypatch):
        """Ctrl-C while a C extension initialises reaches the CLI as an ImportError raised from the
        KeyboardInterrupt (seen: matplotlib's Agg backend, "initialization failed"): still exit 130."""
        from fitkit_cli import _commands

        def run(args, out):
            try:
                raise KeyboardInterrupt
            except KeyboardInterrupt as err:
                raise ImportError("initialization failed") from err

        help_, example, add_args, _ = _commands.COMMANDS["albedo"]
        monkeypatch.setitem(_commands.COMMANDS, "albedo", (help_, example, add_args, run))
        assert main(["albedo", "lambert"]) == 130
        err = capsys.readouterr().err
        assert err.strip() == "fitkit albedo: interrupted"

    def test_interrupt_while_jax_loads_exits_130(self, capsys, monkeypatch):
        """Ctrl-C during the ~1.5 s import of JAX at the start of a command: one line and exit 130, not a
        traceback (the configuration ran outside the command's interrupt handling)."""
        from fitkit_cli import _commands

        def configure_jax():
            raise KeyboardInterrupt

        monkeypatch.setattr(_commands, "configure_jax", configure_jax)
        assert main(["albedo", "lambert"]) == 130
        assert capsys.readouterr().err.strip() == "fitkit albedo: interrupted"

    def test_sigint_during_the_report_keeps_every_previous_output(self, capsys, tmp_path, campaign):
        """A real SIGINT sent to a ``fitkit fit`` process once its report has started writing files: exit 130,
        every previous output byte for byte (a different model: a replaced file would show), nothing staged left.
        (It replaces a test that injected KeyboardInterrupt in-process: the signal is the real event.)"""
        import signal
        import time

        model, header, report = tmp_path / "m.json", tmp_path / "m.h", tmp_path / "rep"
        argv = ["fit", str(campaign), "-m", "lambert+blinn", "-o", str(model), "--export", f"c:{header}",
                "--report", str(report), "-q"]
        assert main(argv) == 0
        before = {p.relative_to(tmp_path): p.read_bytes() for p in tmp_path.rglob("*") if p.is_file()}
        # Python's own SIGINT handler, as in a shell: a pytest-xdist worker ignores SIGINT, a child inherits
        # that, and Python installs its KeyboardInterrupt handler only where SIGINT is not ignored
        child = subprocess.Popen([sys.executable, "-c", "import signal, sys; "
                                  "signal.signal(signal.SIGINT, signal.default_int_handler); "
                                  "from fitkit_cli.main import main; sys.exit(main(sys.argv[1:]))",
                                  *argv, "--loss", "cosine"],
                                 stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=os.environ.copy())
        deadline = time.monotonic() + 240
        try:
            while time.monotonic() < deadline and child.poll() is None:
                if any(p.is_file() for d in tmp_path.glob(".rep.staged-*") for p in d.iterdir()):
                    break
                time.sleep(0.05)
            assert child.poll() is None, "the command ended before its report started: " + child.stderr.read()
            child.send_signal(signal.SIGINT)
            _, err = child.communicate(timeout=120)
        finally:
            if child.poll() is None:
                child.kill()
        assert child.returncode == 130 and "interrupted" in err, (child.returncode, err)
        after = {p.relative_to(tmp_path): p.read_bytes() for p in tmp_path.rglob("*") if p.is_file()}
        assert after == before

    def test_an_interrupt_python_drops_still_keeps_the_previous_outputs(self, tmp_path, campaign):
        """Ctrl-C that arrives while a garbage-collector callback runs (JAX registers one) is printed by Python
        as "Exception ignored" and dropped; seen under load in the test above, the command then went on, replaced
        the model and exited 0. Reproduced exactly: the child raises SIGINT inside a gc callback just before the
        outputs are committed. The command must exit 130 with every previous output in place."""
        model = tmp_path / "m.json"
        model.write_text("the previous model\n")
        child = textwrap.dedent("""
            import gc, signal, sys
            signal.signal(signal.SIGINT, signal.default_int_handler)
            import fitkit._atomic as atomic
            commit = atomic.Staged.commit

            def interrupted_in_gc(self):
                armed = [True]

                def callback(phase, info):
                    if armed:
                        armed.clear()
                        signal.raise_signal(signal.SIGINT)  # the KeyboardInterrupt is raised inside the callback

                gc.callbacks.append(callback)
                try:
                    gc.collect()
                finally:
                    gc.callbacks.remove(callback)
                return commit(self)

            atomic.Staged.commit = interrupted_in_gc
            from fitkit_cli.main import main
            sys.exit(main(sys.argv[1:]))
        """)
        proc = subprocess.run([sys.executable, "-c", child, "fit", str(campaign), "-m", "lambert", "-o", str(model),
                               "-q"], capture_output=True, text=True, timeout=600, env=os.environ.copy())
        assert "Exception ignored" in proc.stderr  # Python did drop the KeyboardInterrupt
        assert proc.returncode == 130 and "interrupted" in proc.stderr, (proc.returncode, proc.stderr)
        assert model.read_text() == "the previous model\n"
        assert sorted(p.name for p in tmp_path.iterdir()) == ["m.json"]  # no temporary left beside it

    def test_report_over_a_foreign_folder_is_refused_before_the_fit(self, capsys, tmp_path, campaign):
        folder = tmp_path / "docs"
        folder.mkdir()
        (folder / "notes.txt").write_text("mine")
        code, _, err = run(capsys, "fit", str(campaign), "-m", "lambert+blinn", "-o", str(tmp_path / "m.json"),
                           "--report", str(folder))
        assert code == 1 and "not a fitkit report" in err and "docs" in err
        assert sorted(p.name for p in tmp_path.iterdir()) == ["docs"] and (folder / "notes.txt").read_text() == "mine"

    def test_missing_data_file(self, capsys, tmp_path):
        code, _, err = run(capsys, "fit", str(tmp_path / "nope.csv"), "-m", "lambert", "-o", str(tmp_path / "m.json"))
        assert code == 1 and "nope.csv" in err
        assert list(tmp_path.iterdir()) == []

    def test_malformed_data_file(self, capsys, tmp_path):
        bad = tmp_path / "bad.csv"
        bad.write_text("theta_i,phi_i,theta_o,phi_o,value\n10,0,20,180,abc\n")
        code, _, err = run(capsys, "fit", str(bad), "-m", "lambert", "-o", str(tmp_path / "m.json"))
        assert code == 1 and "bad.csv" in err
        assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.csv"]

    def test_single_incidence_exits_2_and_keeps_the_model(self, capsys, tmp_path):
        data = tmp_path / "sweep.csv"
        assert main(["synth", "--material", "plastic", "--geometry", "sweep:theta_i=30", "-o", str(data), "-q"]) == 0
        code, out, err = run(capsys, "fit", str(data), "-m", "lambert+blinn", "-o", str(tmp_path / "m.json"), "--json")
        assert code == 2 and "single incidence" in err
        assert json.loads(out)["result"] == "single_incidence" and (tmp_path / "m.json").is_file()

    def test_unwritable_output(self, capsys, tmp_path, campaign):
        code, _, err = run(capsys, "fit", str(campaign), "-m", "lambert", "-o", str(tmp_path / "no" / "m.json"))
        assert code == 1 and "does not exist" in err


class TestApprox:
    def test_table_files(self, capsys, tmp_path):
        code, out, _ = run(capsys, "approx", "--exponents", "10:100", "--count", "3", "--degree", "3",
                           "-o", str(tmp_path / "t"), "--json")
        assert code == 0
        outputs = json.loads(out)["outputs"]
        assert sorted(pathlib_suffixes(outputs)) == [".exr", ".glsl", ".h", ".hlsl", ".json"]

    def test_bad_range(self, capsys, tmp_path):
        code, _, err = run(capsys, "approx", "--exponents", "100", "-o", str(tmp_path / "t"))
        assert code == 1 and "LO:HI" in err and list(tmp_path.iterdir()) == []


def pathlib_suffixes(paths):
    import pathlib

    return [pathlib.Path(p).suffix for p in paths]


class TestChart:
    def test_error_vs_exponent(self, capsys, tmp_path):
        target = tmp_path / "c.png"
        code, _, _ = run(capsys, "chart", "error-vs-exponent", "--points", "2", "--degree", "3", "-o", str(target), "-q")
        assert code == 0 and target.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"

    def test_unknown_chart(self, capsys, tmp_path):
        with pytest.raises(SystemExit) as exc:
            main(["chart", "pie", "-o", str(tmp_path / "c.png")])
        assert exc.value.code == 1


class TestBench:
    def test_unknown_benchmark(self, capsys):
        with pytest.raises(SystemExit) as exc:
            main(["bench", "nope"])
        assert exc.value.code == 1


class TestSelect:
    def test_select_json_and_model(self, capsys, tmp_path):
        data = tmp_path / "clay.csv"
        assert main(["synth", "--material", "plastic", "--geometry", "hemisphere:n=1500", "--seed", "2",
                     "-o", str(data), "-q"]) == 0
        chosen = tmp_path / "chosen.json"
        # the reference's trend is tests/test_select.py's subject: interpolation alone here, one loss
        code, out, err = run(capsys, "select", str(data), "--ladder", "lambert,lambert+blinn", "--size", "32",
                             "--tolerance", "0.5", "--trend", "none", "--loss", "cosine", "-o", str(chosen), "--json")
        assert code == 0, err
        doc = json.loads(out)
        assert all({"spec", "cost", "error"} <= set(c) for c in doc["candidates"])
        # the rule, from the table itself: the cheapest candidate within the tolerance (Lambert alone cannot
        # draw a plastic's highlight: its error is above 0.5, so the choice is the Blinn model)
        errors = {c["spec"]: c["error"] for c in doc["candidates"]}
        assert errors["lambert"] > 0.5 >= errors["lambert+blinn"], errors
        assert doc["chosen"] == "lambert+blinn"
        assert fitkit.load_model(chosen).lobes[1].__class__ is fitkit.BlinnPhong
        assert chosen.is_file()

    def test_select_stops_at_the_first_within_tolerance_unless_all(self, capsys, tmp_path):
        data = tmp_path / "clay.csv"
        assert main(["synth", "--material", "plastic", "--geometry", "hemisphere:n=400", "--seed", "2",
                     "-o", str(data), "-q"]) == 0
        common = ("select", str(data), "--ladder", "lambert,lambert+blinn", "--size", "16", "--tolerance", "1000",
                  "--trend", "none", "--loss", "cosine")
        code, out, err = run(capsys, *common)
        assert code == 0, err
        assert "[1/2] lambert:" in err and "[2/2]" not in err and "chosen: lambert" in err
        code, out, err = run(capsys, *common, "--all", "--json")
        assert code == 0, err
        doc = json.loads(out)
        assert [c["spec"] for c in doc["candidates"]] == ["lambert", "lambert+blinn"] and doc["complete"]
        assert doc["chosen"] == "lambert" and "[2/2] lambert+blinn:" in err
        code, out, err = run_process(capsys, *common, "-q")  # nothing at all, C libraries included
        assert code == 0 and err == "" and out == ""

    def test_unknown_spec_in_ladder(self, capsys, tmp_path, campaign):
        code, _, err = run(capsys, "select", str(campaign), "--ladder", "lambert,nope", "-o", str(tmp_path / "c.json"))
        assert code == 1 and "nope" in err and not (tmp_path / "c.json").exists()


class TestReport:
    def test_report_from_fitted_model(self, capsys, tmp_path, campaign):
        model = tmp_path / "m.json"
        assert main(["fit", str(campaign), "-m", "lambert+blinn", "-o", str(model), "-q"]) == 0
        out_dir = tmp_path / "rep"
        code, out, err = run(capsys, "report", str(model), "--data", str(campaign), "--size", "32",
                             "-o", str(out_dir), "--json")
        assert code == 0, err
        page = out_dir / "index.html"
        assert json.loads(out)["output"] == str(page) and page.is_file()
        html = page.read_text()
        import re

        images = re.findall(r"""<img[^>]+src=["']([^"']+)["']""", html)
        assert images and all((out_dir / src).is_file() for src in images)

    def test_missing_model(self, capsys, tmp_path, campaign):
        code, _, err = run(capsys, "report", str(tmp_path / "nope.json"), "--data", str(campaign),
                           "-o", str(tmp_path / "rep"))
        assert code == 1 and "nope.json" in err and not (tmp_path / "rep").exists()

    def test_unwritable_output(self, capsys, tmp_path, campaign):
        model = tmp_path / "m.json"
        assert main(["export", "blinn(20)", "-o", str(model), "-q"]) == 0
        code, _, err = run(capsys, "report", str(model), "--data", str(campaign), "-o", str(tmp_path / "a" / "b"))
        assert code == 1 and len(err.strip().splitlines()) == 1


class TestDemo:
    def test_quick_demo_leaves_model_header_report(self, capsys, tmp_path):
        code, out, err = run(capsys, "demo", "--quick", "-o", str(tmp_path / "demo"), "--json")
        assert code == 0, err
        doc = json.loads(out)
        outputs = doc["outputs"]
        # the known truth beside the fit, in one parametrisation (albedo at normal incidence), in every output
        rows = {r["quantity"]: r for r in doc["truth_vs_fit"]}
        n = rows["lobe 1 (BlinnPhong) n"]
        assert n["truth"] == 200.0 and n["relative_error"] < 0.1
        share = rows["lobe 1 (BlinnPhong) albedo at normal incidence"]
        assert share["truth"] == pytest.approx([0.06] * 3) and max(share["relative_error"]) < 0.2
        assert "known truth beside the fit" in err and "albedo at normal incidence" in err
        page = (tmp_path / "demo" / "report" / "index.html").read_text()
        assert "Known truth beside the fit" in page
        assert json.loads((tmp_path / "demo" / "report" / "report.json").read_text())["truth_vs_fit"] == doc["truth_vs_fit"]
        assert set(outputs) >= {"campaign", "model", "header", "report"}
        for path in outputs.values():
            assert (tmp_path / "demo").joinpath(path).is_file() or __import__("pathlib").Path(path).is_file()
        # the page a new user opens first, in a real browser: every image loads, no page or console error
        index = tmp_path / "demo" / "report" / "index.html"
        check_report_files(index)
        open_in_chromium(index, tmp_path, ARTIFACTS / "report_demo_quick.png")

    def test_unwritable_output(self, capsys, tmp_path):
        blocker = tmp_path / "file"
        blocker.write_text("x")
        code, _, err = run(capsys, "demo", "-o", str(blocker / "demo"))
        assert code == 1 and len(err.strip().splitlines()) == 2  # the progress line and the error


class TestCache:
    def test_warm_info_clear(self, capsys, tmp_path, monkeypatch):
        """warm compiles into $FITKIT_CACHE_DIR (a subprocess: the suite's own cache folder stays this
        process's), info counts what is there, clear removes fitkit's entries and nothing else."""

        folder = tmp_path / "cache"
        monkeypatch.setenv("FITKIT_CACHE_DIR", str(folder))
        code, out, err = run(capsys, "cache", "info", "--json")
        assert code == 0 and json.loads(out)["entries"]["programs"] == 0 and not json.loads(out)["exists"]
        env = dict(os.environ, FITKIT_CACHE_DIR=str(folder))
        env.pop("FITKIT_NO_CACHE", None)
        proc = subprocess.run([sys.executable, "-m", "fitkit_cli.main", "cache", "warm", "--ladder", "lambert+blinn",
                               "--loss", "l2", "--samples", "50", "--channels", "1", "--json"],
                              capture_output=True, text=True, env=env, timeout=600)
        assert proc.returncode == 0, proc.stderr
        assert [p["spec"] for p in json.loads(proc.stdout)["programs"]] == ["lambert+blinn"]
        assert "cache warm: lambert+blinn (l2)" in proc.stderr
        code, out, err = run(capsys, "cache", "info", "--json")
        doc = json.loads(out)
        assert code == 0 and doc["entries"]["programs"] >= 2 and doc["entries"]["compiled"] >= 2 and doc["bytes"] > 0
        keep = folder / "mine.txt"
        keep.write_text("not fitkit's")
        code, out, err = run(capsys, "cache", "clear")
        assert code == 0 and "removed" in err
        code, out, err = run(capsys, "cache", "info", "--json")
        assert sum(json.loads(out)["entries"].values()) == 0 and keep.read_text() == "not fitkit's"

    def test_warm_checks_its_arguments_first(self, capsys, tmp_path, monkeypatch):
        monkeypatch.setenv("FITKIT_NO_CACHE", "1")
        code, _, err = run(capsys, "cache", "warm")
        assert code == 1 and "FITKIT_NO_CACHE" in err


class TestPhysicsAtTheDoor:
    """A model that is not physical (max albedo above 1) is refused at export, or written marked as such."""

    @pytest.mark.parametrize("ext", [".h", ".glsl", ".hlsl", ".json", ".exr"])
    def test_refused_and_nothing_changed(self, capsys, tmp_path, ext):
        target = tmp_path / f"m{ext}"
        target.write_bytes(b"old")
        rc, out, err = run(capsys, "export", "blinn(1)", "-o", str(target))  # raw (N·H)^1: albedo 2.86
        assert rc == 1 and out == ""
        assert err.count("\n") == 1 and f"{target}: refusing to export a model that is not physical" in err
        assert "max albedo 2.86028 > 1" in err and "--allow-unphysical" in err
        assert target.read_bytes() == b"old" and sorted(p.name for p in tmp_path.iterdir()) == [target.name]

    def test_allowed_with_one_warning_and_marked(self, capsys, tmp_path):
        import fitkit.export

        for ext in (".h", ".json", ".exr"):
            target = tmp_path / f"m{ext}"
            rc, _, err = run(capsys, "export", "blinn(1)", "-o", str(target), "--allow-unphysical")
            warned = [line for line in err.splitlines() if "warning:" in line]
            assert rc == 0 and len(warned) == 1 and "not physical" in warned[0], err
        assert tmp_path.joinpath("m.h").read_text().startswith("/* fitkit: NOT PHYSICAL")
        assert "max albedo 2.86028" in json.loads(tmp_path.joinpath("m.json").read_text())["unphysical"]
        _, attributes = fitkit.export.read_exr_table(tmp_path / "m.exr")
        assert "max albedo" in attributes["fitkit.unphysical"]
        # the marked model file loads (to inspect it) but is refused again at the next export
        rc, _, err = run(capsys, "export", str(tmp_path / "m.json"), "-o", str(tmp_path / "again.h"))
        assert rc == 1 and "not physical" in err and not (tmp_path / "again.h").exists()

    def test_microfacet_bound_and_measured_cases(self, tmp_path):
        import numpy as np

        import fitkit
        from fitkit._energy_report import physical_violation

        assert physical_violation(fitkit.GGX(0.3)) is None  # the unit bound decides, no quadrature
        assert "max albedo" in physical_violation(fitkit.Model([fitkit.GGX(0.3)], np.array([[2.0]])))  # measured
        assert physical_violation(fitkit.Model([fitkit.Lambert(), fitkit.SchlickFresnel(fitkit.GGX(0.2), 0.04)],
                                               np.array([[0.5], [0.4]]))) is None
        with pytest.raises(ValueError, match="not physical"):
            fitkit.export.write(fitkit.Model([fitkit.Lambert()], np.array([[1.2]])), tmp_path / "x.h")

    def test_albedo_never_calls_a_negative_maximum_conserving(self):
        import numpy as np

        import fitkit

        report = fitkit.albedo_report(fitkit.Model([fitkit.Lambert()], np.array([[-0.5]])))
        assert report["conserves_energy"] is False


class TestQualityWarning:
    """Converged is not the same as good: a fit that explains little says so in the summary, the JSON and the
    report, and a good one does not."""

    def test_poor_fit_warns_everywhere(self, capsys, tmp_path):
        data = tmp_path / "mirror.csv"
        assert main(["synth", "--material", "near_mirror", "--noise", "mult:0.01", "--seed", "2", "-o", str(data),
                     "-q"]) == 0
        code, out, err = run(capsys, "fit", str(data), "-m", "lambert", "-o", str(tmp_path / "m.json"), "--json",
                             "--report", str(tmp_path / "rep"))
        doc = json.loads(out)
        assert code == 0 and doc["converged"] and doc["rel_rmse"] >= 0.5, doc["rel_rmse"]
        assert "explains little" in doc["quality_warning"]
        assert "warning: the model explains little" in err
        assert set(doc["times"]) == {"read", "fit", "write"} and "took " in err
        page = (tmp_path / "rep" / "index.html").read_text()
        assert "class='warning'" in page and "explains little" in page
        assert "explains little" in json.loads((tmp_path / "rep" / "report.json").read_text())["fit"]["quality_warning"]

    def test_good_fit_has_no_warning(self, capsys, tmp_path, campaign):
        code, out, err = run(capsys, "fit", str(campaign), "-m", "lambert+blinn", "-o", str(tmp_path / "m.json"),
                             "--json")
        doc = json.loads(out)
        assert code == 0 and doc["rel_rmse"] < 0.05 and doc["quality_warning"] is None and "warning:" not in err


class TestCommandLineVocabulary:
    """Errors at the command line name the option, not the library function behind it."""

    def test_unknown_term_names_the_option(self, capsys, tmp_path, campaign):
        code, _, err = run(capsys, "fit", str(campaign), "-m", "lambert+foo", "-o", str(tmp_path / "m.json"))
        assert code == 1 and "-m/--model 'lambert+foo': unknown term 'foo'" in err and "parse_spec(" not in err
        code, _, err = run(capsys, "select", str(campaign), "--ladder", "lambert,foo")
        assert code == 1 and "--ladder 'foo': unknown term 'foo'" in err and "parse_spec(" not in err

    def test_unknown_extension_names_the_format_option(self, capsys, tmp_path):
        code, _, err = run(capsys, "export", "blinn(100)", "-o", str(tmp_path / "x.txt"))
        assert code == 1 and "--format {c,glsl,hlsl,mitsuba,exr,json}" in err and "format=" not in err
        assert list(tmp_path.iterdir()) == []


def test_physics_check_is_remembered_by_content(tmp_path, monkeypatch):
    """The dense max albedo of an export's physics check is kept in the cache by the model's content: the same
    model skips the quadrature next time, an edited one (same file name) is measured again."""
    import numpy as np

    import fitkit
    from fitkit import _energy_report

    monkeypatch.setattr(_energy_report, "cache_folder", lambda: tmp_path / "cache")  # this test's own folder
    # Beckmann with Fresnel, bright enough that its bound (F ≤ 1: the unit bound, the next test) does not decide:
    # measured (max albedo 0.3 + 1.5 · 0.452 = 0.978 in the first channel)
    model = fitkit.Model([fitkit.Lambert(), fitkit.SchlickFresnel(fitkit.Beckmann(0.2), 0.04)],
                         np.array([[0.3, 0.2, 0.1], [1.5, 1.5, 1.5]]), channels=("r", "g", "b"))
    assert _energy_report.physical_violation(model) is None
    assert len(list((tmp_path / "cache" / "physics").glob("*.json"))) == 1
    calls = []
    monkeypatch.setattr(_energy_report, "max_albedo", lambda m: calls.append(m) or fitkit.max_albedo(m))
    assert _energy_report.physical_violation(model) is None and calls == []  # remembered
    brighter = fitkit.Model(model.lobes, np.array([[0.3, 0.2, 0.1], [3.0, 3.0, 3.0]]), channels=("r", "g", "b"))
    assert "max albedo" in _energy_report.physical_violation(brighter) and len(calls) == 1  # measured


def test_export_says_when_it_measures_the_energy(capsys, tmp_path, monkeypatch):
    """A physics check that needs the dense quadrature (seconds, tens of seconds for a Smith-masked polynomial NDF)
    is announced on stderr before it starts (``on_measure``, called by the check only when it measures); a model
    whose measurement is remembered, or whose bounds decide, is exported without the line; -q silences it."""
    import numpy as np

    import fitkit
    from fitkit import _energy_report

    monkeypatch.setattr(_energy_report, "cache_folder", lambda: tmp_path / "cache")  # this test's own folder
    # the previous test's lobes (the same compiled quadrature), other weights: bounds 1.75, measured 0.93
    model = fitkit.Model([fitkit.Lambert(), fitkit.SchlickFresnel(fitkit.Beckmann(0.2), 0.04)],
                         np.array([[0.25, 0.2, 0.1], [1.5, 1.5, 1.5]]), channels=("r", "g", "b"))
    fitkit.save_model(model, tmp_path / "m.json")
    measured = []
    assert _energy_report.physical_violation(fitkit.GGX(0.3), on_measure=lambda: measured.append("ggx")) is None
    assert measured == []  # the unit bound decides: nothing to announce
    rc, out, err = run(capsys, "-q", "export", tmp_path / "m.json", "-o", tmp_path / "quiet.h")
    assert rc == 0 and out == "" and err == ""
    monkeypatch.setattr(_energy_report, "cache_folder", lambda: tmp_path / "cache2")  # forget it again
    rc, _, err = run(capsys, "export", tmp_path / "m.json", "-o", tmp_path / "m.h")
    lines = err.splitlines()
    assert rc == 0 and len(lines) == 2 and "dense quadrature" in lines[0] and lines[1].startswith("wrote"), err
    # remembered: the next export goes straight to writing
    assert _energy_report.physical_violation(model, on_measure=lambda: measured.append("m")) is None and measured == []
    rc, _, err = run(capsys, "export", tmp_path / "m.json", "-o", tmp_path / "again.h")
    assert rc == 0 and "dense quadrature" not in err and err.startswith("wrote"), err
    negative = fitkit.Model([fitkit.Lambert()], np.array([[-1.0]]))
    assert _energy_report.physical_violation(negative, on_measure=lambda: measured.append("neg")) is not None
    assert measured == []  # refused before anything is measured


def test_fresnel_bounds_decide_without_a_quadrature(monkeypatch):
    """A Fresnel lobe is bounded by its base lobe (F ≤ 1), GGX with Fresnel also by the albedo table's maximum ×
    MARGIN, so a model well inside the budget passes the export's physics check with no dense quadrature (no
    program to compile); near the budget, or outside the table's range of α, the dense ``fitkit.max_albedo``
    decides."""
    import numpy as np

    import fitkit
    from fitkit import _energy_report
    from fitkit._fit._energy import MARGIN, bound_without_quadrature

    monkeypatch.setattr(_energy_report, "cache_folder", lambda: None)  # nothing remembered: every call decides
    calls = []
    monkeypatch.setattr(_energy_report, "max_albedo", lambda m: calls.append(m) or fitkit.max_albedo(m))
    coat = fitkit.SchlickFresnel(fitkit.GGX(0.2), 0.04)
    model = fitkit.Model([fitkit.Lambert(), coat], np.array([[0.3, 0.2, 0.1], [0.5, 0.5, 0.5]]))
    assert _energy_report.physical_violation(model) is None and calls == []
    # a polynomial NDF with Fresnel (the unit bound) and Blinn with Fresnel (Blinn's closed-form normal albedo)
    ndf = fitkit.Model([fitkit.Lambert(), fitkit.SchlickFresnel(fitkit.PolyNDF([1.0, 0.5, 0.2], 0.8), 0.04)],
                       np.array([[0.5], [0.4]]))
    blinn = fitkit.Model([fitkit.Lambert(), fitkit.SchlickFresnel(fitkit.BlinnPhong(100.0), 0.04)],
                         np.array([[0.5], [0.02]]))
    assert _energy_report.physical_violation(ndf) is None and _energy_report.physical_violation(blinn) is None
    assert calls == []
    dense = float(np.asarray(fitkit.max_albedo(fitkit.Model([coat], np.array([[1.0]]))).value)[0])
    (term,) = fitkit._model_file.spec_of_model(fitkit.Model([coat], np.array([[1.0]]))).terms
    bound = bound_without_quadrature(term, coat)
    assert dense <= bound <= MARGIN * dense * 1.003  # an upper bound, within the table's accuracy of the maximum
    # physical, but the bound exceeds the budget: measured, and passes
    assert _energy_report.physical_violation(fitkit.Model([coat], np.array([[0.995 / dense]]))) is None
    assert len(calls) == 1
    # not physical: measured, and refused
    assert "max albedo" in _energy_report.physical_violation(fitkit.Model([coat], np.array([[1.01 / dense]])))
    assert len(calls) == 2
    # α below the table's range, a weight above 1 (the unit bound does not decide): measured, and decided by it
    sharp = fitkit.Model([fitkit.SchlickFresnel(fitkit.GGX(5e-4), 0.04)], np.array([[1.2]]))
    measured = float(np.asarray(fitkit.max_albedo(sharp).value)[0])
    assert (_energy_report.physical_violation(sharp) is None) == (measured <= 1.0 + 1e-6) and len(calls) == 3


def test_render_without_mitsuba_is_one_line(tmp_path, capsys, monkeypatch):
    """``fitkit render`` where Mitsuba cannot be imported: exit 1, one line naming the extra, nothing written."""
    monkeypatch.setitem(sys.modules, "mitsuba", None)
    fitkit.save_model(fitkit.Model([fitkit.Lambert()], [[0.5, 0.4, 0.3]]), tmp_path / "m.json")
    code = main(["render", str(tmp_path / "m.json"), "--size", "16", "--spp", "1", "-o", str(tmp_path / "s.exr")])
    err = capsys.readouterr().err.strip()
    assert code == 1 and "fitkit[mitsuba]" in err and len(err.splitlines()) == 1, err
    assert not (tmp_path / "s.exr").exists() and not (tmp_path / "s.png").exists()


class TestXlaOption:
    """The command line's XLA option (fitkit/_xla.py): added where the installed jaxlib is checked to know it, a
    user's own setting kept, other flags kept, nothing added for an unchecked jaxlib (XLA aborts on an unknown
    flag)."""

    def test_added_beside_other_flags(self):
        from fitkit import _xla

        assert _xla._jaxlib_version() in _xla.CHECKED_JAXLIB  # the installed one: else the rest says nothing
        env = {}
        assert _xla.use_fast_compile(env) and env["XLA_FLAGS"] == _xla.FAST_COMPILE
        env = {"XLA_FLAGS": "--xla_force_host_platform_device_count=2"}
        assert _xla.use_fast_compile(env)
        assert env["XLA_FLAGS"].split() == ["--xla_force_host_platform_device_count=2", _xla.FAST_COMPILE]
        assert _xla.use_fast_compile(env) and env["XLA_FLAGS"].count(_xla.FAST_COMPILE) == 1  # once

    def test_user_setting_and_unchecked_jaxlib_are_left_alone(self, monkeypatch):
        from fitkit import _xla

        env = {"XLA_FLAGS": "--xla_cpu_use_fusion_emitters=true"}
        assert not _xla.use_fast_compile(env) and env == {"XLA_FLAGS": "--xla_cpu_use_fusion_emitters=true"}
        monkeypatch.setattr(_xla, "_jaxlib_version", lambda: (9, 9))
        env = {}
        assert not _xla.use_fast_compile(env) and env == {}

    def test_a_command_process_runs_with_it(self, tmp_path):
        """The child's own XLA_FLAGS, printed by the command's process after the command configured JAX."""
        from fitkit import _xla

        env = {k: v for k, v in os.environ.items() if k != "XLA_FLAGS"}
        child = ("import os, sys; from fitkit_cli.main import main; code = main(sys.argv[1:]); "
                 "print(os.environ.get('XLA_FLAGS', ''), file=sys.stderr); sys.exit(code)")
        proc = subprocess.run([sys.executable, "-c", child, "-q", "albedo", "lambert"], capture_output=True,
                              text=True, env=env, timeout=300)
        assert proc.returncode == 0 and proc.stderr.split() == [_xla.FAST_COMPILE], proc.stderr
