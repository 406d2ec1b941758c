"""The measured tables of README.md and docs/*.md, rendered from the JSON files under docs/results/ that the
measuring commands write, so that a table cannot drift from its data.

    .venv/bin/python tools/doc_tables.py --write     # render every table into the docs
    .venv/bin/python tools/doc_tables.py --check     # exit 1 naming each table that differs (the test suite runs it)
    .venv/bin/python tools/doc_tables.py --list      # each table: document, renderer, sources

A table in a document is a block

    <!-- table: RENDERER docs/results/FILE.json [docs/results/OTHER.json ...] -->
    ...rendered Markdown...
    <!-- end table -->

RENDERER is one of ``RENDERERS``; it takes the sources' JSON (the text of a ``.md`` source), in the marker's
order, and returns Markdown.
Everything between the markers is the renderer's output and is replaced by ``--write``. Where a source does not
exist yet (a measurement not yet run), the block says so and which command writes it; ``--check`` lists it as
missing without failing. ``make docs-results`` reruns the measuring commands and then ``--write``.
"""

from __future__ import annotations

import argparse
import json
import math
import re
import sys
from collections.abc import Callable
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
DOCUMENTS = ("README.md", "docs/*.md")
BLOCK = re.compile(r"(<!-- table: (?P<name>[\w-]+) (?P<sources>\S+(?: \S+)*) -->\n)(?P<body>.*?)(<!-- end table -->)",
                   re.S)

RENDERERS: dict[str, Callable[..., str]] = {}


def renderer(name: str):
    def register(func):
        RENDERERS[name] = func
        return func
    return register


def _rate(x: float) -> str:
    return f"{x / 1e6:.2f} M" if x >= 1e6 else f"{x:,.0f}"


@renderer("bench")
def bench_table(data: dict) -> str:
    """``taichi-sail bench`` rows: engine, backend, size, boat-steps/s, CPU time, the ratio to cpu f64."""
    rows = data["rows"]
    ref = {(r["engine"], r["n_boats"]): r for r in rows if r.get("arch", "cpu") == "cpu" and r["precision"] == "f64"
           and r["engine"] != "numpy"}
    lines = ["| engine | backend | boats | boat-steps/s | CPU us per boat-step "
             "| x cpu f64: by boat-steps/s, by CPU time |",
             "|---|---|---|---|---|---|"]
    order = {"taichi": 0, "taichi+autopilot": 1, "numpy": 2}
    for r in sorted(rows, key=lambda r: (order.get(r["engine"], 9), r["n_boats"], r.get("arch", "cpu") != "cpu",
                                         r["precision"] != "f64")):
        base = ref.get((r["engine"], r["n_boats"]))
        ratio = (f"{r['boat_steps_per_s'] / base['boat_steps_per_s']:.2f}, "
                 f"{base['cpu_us_per_boat_step'] / r['cpu_us_per_boat_step']:.2f}") if base else "-"
        lines.append(f"| {r['engine']} | {r.get('arch', 'cpu')} {r['precision']} | {r['n_boats']:,} | "
                     f"{_rate(r['boat_steps_per_s'])} | {r['cpu_us_per_boat_step']:.3f} | {ratio} |")
    m = data["machine"]
    load = m.get("load_average") or [float("nan")]
    devices = sorted({f"{r.get('arch', 'cpu')}: {r['device']}" for r in rows if r.get("device")})
    lines += ["", f"{m.get('cpu', '?')}, {m['cpu_count']} cores, taichi {m.get('taichi', '?')}, {m['date_utc'][:10]}, "
                  f"load average {load[0]:.2f} at the end; devices: {'; '.join(devices) or '-'}."]
    return "\n".join(lines)


@renderer("backends-ensemble")
def backends_ensemble_table(data: dict) -> str:
    """tools/backends_check.py: the default ensemble per backend, answers and speed against cpu f64."""
    return _tool("backends_check").markdown(data)


@renderer("compile-times")
def compile_times_table(data: dict) -> str:
    """tools/compile_times.py: first launches per backend and compile option."""
    return _tool("compile_times").markdown(data)


def _tool(name: str):
    """tools/NAME.py as a module (the tools are scripts, not a package)."""
    import importlib.util

    spec = importlib.util.spec_from_file_location(name, ROOT / "tools" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module  # a dataclass in the tool looks its module up there
    spec.loader.exec_module(module)
    return module


def _power_of_ten(n: int) -> str:
    """10000 -> '1e4'."""
    mantissa, exponent = f"{n:.0e}".split("e")
    return f"{mantissa}e{int(exponent)}"


def _times(x: float) -> str:
    return f"{x:.1f}x" if x < 10 else f"{x:.0f}x"


def _percent(x: float) -> str:
    return f"{100 * x:.0f}"


def _percent_1(x: float) -> str:
    """A share in per cent to 0.1, halves rounded up (0.8125 -> 81.3, as 104 of 128 episodes reads)."""
    return f"{math.floor(1000 * x + 0.5) / 10:.1f}"


def _sync_row(n: int, sources: tuple[dict, ...]) -> tuple[dict | None, bool]:
    """The first row for ``n`` environments that timed SyncVectorEnv, and whether it comes from a later source."""
    for i, data in enumerate(sources):
        for r in data["rows"]:
            if r["n"] == n and "sync_env_steps_s" in r:
                return r, i > 0
    return None, False


HEADLINE_ENVS = 10_000
"""The vector env's size the README quotes; its row of the throughput table is in bold."""


@renderer("performance")
def performance_table(bench: dict, env: dict, *more_env: dict) -> str:
    """README's performance table: bench.json's kernel rates and memory, env_throughput.json's vector env at
    ``HEADLINE_ENVS`` (its SyncVectorEnv ratio from the first source that timed it)."""
    rows = {(r["engine"], r["precision"], r["n_boats"]): r for r in bench["rows"] if r.get("arch", "cpu") == "cpu"}
    sizes, precisions = bench["settings"]["sizes"], bench["settings"]["precisions"]

    def rates(engine, precision):
        return " / ".join(f"{_rate(rows[engine, precision, n]['boat_steps_per_s'])}" for n in sizes)

    date, load = bench["machine"]["date_utc"][:10], bench["machine"]["load_average"][0]
    speedups = " / ".join(
        f"{rows['taichi', 'f64', n]['boat_steps_per_s'] / rows['numpy', 'f64', n]['boat_steps_per_s']:.1f}x"
        for n in sizes if ("numpy", "f64", n) in rows)
    kernel = "; ".join(f"{p} {rates('taichi', p)}" + (f" ({speedups} the NumPy engine)" if p == "f64" and speedups
                                                        else "") for p in precisions)
    autopilot = "; ".join(f"{p} {rates('taichi+autopilot', p)}" for p in precisions)
    memory = bench["memory"]
    command = f"`taichi-sail bench --sizes {','.join(map(str, sizes))} --precisions {','.join(precisions)}`"
    e = next(r for r in env["rows"] if r["n"] == HEADLINE_ENVS)
    sync, _ = _sync_row(HEADLINE_ENVS, (env, *more_env))
    sync_text = f", {_times(sync['vector_over_sync'])} SyncVectorEnv" if sync else ""
    vulkan = {(r["engine"], r["n_boats"]): r for r in bench["rows"] if r.get("arch") == "vulkan"}
    vulkan_rows = []
    if vulkan:
        def vulkan_rates(engine):
            return " / ".join(f"{_rate(vulkan[engine, n]['boat_steps_per_s'])}" for n in sizes if (engine, n) in vulkan)

        device = next(iter(vulkan.values()))["device"].split(" (")[0]
        vulkan_rows = [f"| Vulkan f32 on {device} (Mesa's driver on the CPU), boat-steps/s: kernel; + autopilot | "
                       f"{command[:-1]} --arch cpu,vulkan` | {vulkan_rates('taichi')}; "
                       f"{vulkan_rates('taichi+autopilot')} |"]
    return "\n".join([
        "| what | command | measured |",
        "|---|---|---|",
        f"| Taichi kernel, boat-steps/s, N = {' / '.join(_power_of_ten(n) for n in sizes)} | {command} | {kernel} "
        f"({date}, load {load:.1f}) |",
        f"| kernel + autopilot, boat-steps/s | same | {autopilot} ({date}) |",
        *vulkan_rows,
        f"| memory per boat, {_power_of_ten(memory['n_boats'])} boats {memory['precision']} | same | "
        f"{memory['bytes_per_boat']:.0f} bytes ({memory['peak_growth_bytes'] / 2**20:.0f} MiB) |",
        f"| Gymnasium vector env, N = {_power_of_ten(HEADLINE_ENVS)}, control_dt 0.2 s | "
        f"`tools/env_throughput.py --sizes {HEADLINE_ENVS}` | {e['vector_env_steps_s']:,.0f} env-steps/s: "
        f"{_percent(e['vector_over_kernel'])} % of the bare kernel{sync_text} |",
    ])


@renderer("env-throughput")
def env_throughput_table(data: dict, *more: dict) -> str:
    """docs/envs.md: tools/env_throughput.py's rows; SyncVectorEnv where the first source did not time it comes
    from a later one (marked (*)). A ratio of 10x or more, and the vector env over the kernel at
    ``HEADLINE_ENVS``, are in bold."""
    lines = ["| N | vector env-steps/s | x K = boat-steps/s / kernel alone | vector / kernel: median (range) | "
             "SyncVectorEnv env-steps/s | vector / sync |", "|---|---|---|---|---|---|"]
    for r in data["rows"]:
        low, high = r["vector_over_kernel_range"]
        ratio = f"{_percent(r['vector_over_kernel'])} % ({_percent(low)}-{_percent(high)} %)"
        if r["n"] == HEADLINE_ENVS:
            ratio = f"**{ratio}**"
        sync, later = _sync_row(r["n"], (data, *more))
        if sync is None:
            sync_cells = "not run | -"
        else:
            mark = " (*)" if later else ""
            times = _times(sync["vector_over_sync"])
            times = f"**{times}**" if sync["vector_over_sync"] >= 10 else times
            sync_cells = f"{sync['sync_env_steps_s']:,.0f}{mark} | {times}{mark}"
        lines.append(f"| {r['n']:,} | {r['vector_env_steps_s']:,.0f} | {r['vector_boat_steps_s']:,.0f} / "
                     f"{r['kernel_boat_steps_s']:,.0f} | {ratio} | {sync_cells} |")
    return "\n".join(lines)


@renderer("env-backends")
def env_backends_table(*sources: dict) -> str:
    """docs/scale.md: tools/env_throughput.py at one size per backend (one source each): the vector env against
    the kernel launched as the env launches it and in long launches."""
    lines = ["| backend | N | vector env-steps/s | x K = boat-steps/s | kernel, K steps a launch | vector / that | "
             "kernel, 256 steps a launch | vector / that | load |", "|---|---|---|---|---|---|---|---|---|"]
    for data in sources:
        for r in data["rows"]:
            lines.append(f"| {data['arch']} {data['precision']} | {r['n']:,} | {r['vector_env_steps_s']:,.0f} | "
                         f"{r['vector_boat_steps_s']:,.0f} | {r['kernel_boat_steps_s']:,.0f} | "
                         f"{_percent(r['vector_over_kernel'])} % | {r['kernel_long_launch_boat_steps_s']:,.0f} | "
                         f"{_percent(r['vector_over_long_launch_kernel'])} % | "
                         f"{r['load_before_after'][0]}-{r['load_before_after'][1]} |")
    return "\n".join(lines)


CEM_THRESHOLD = 0.8
"""The learning table's first iteration: the mean policy at this share of the autopilot's arrival rate."""


@renderer("cem")
def cem_table(*sources: dict) -> str:
    """docs/envs.md: tools/train_cem.py's runs, given as pairs (cem_seedS.json, cem_seedS_evaluation.json). The
    threshold is against the autopilot of the training run; the held-out columns are the evaluation's."""
    if len(sources) % 2:
        raise SystemExit("doc_tables: cem takes pairs of sources: cem_seedS.json cem_seedS_evaluation.json")
    lines = ["| seed | training | first iteration with the mean policy >= 80 % of the autopilot's rate | held-out: "
             "policy arrived / failed / mean time | autopilot arrived / failed / mean time | policy / autopilot "
             "arrival |", "|---|---|---|---|---|---|"]

    def outcome(h):
        return (f"{_percent_1(h['arrival_rate'])} % / {_percent_1(h['failure_rate'])} % / "
                f"{h['mean_arrival_time_s']:.1f} s")

    for run, evaluation in zip(sources[::2], sources[1::2]):
        goal = CEM_THRESHOLD * run["held_out"]["autopilot"]["arrival_rate"]
        first = next((it for it in run["iterations"] if it["mean_policy"]["arrival_rate"] >= goal), None)
        first_text = "never"
        if first:
            first_text = (f"{first['iteration']} ({first['wall_s']:.0f} s): "
                          f"{_percent_1(first['mean_policy']['arrival_rate'])} %")
        held = evaluation["held_out"]
        lines.append(f"| {run['options']['seed']} | {len(run['iterations'])} iterations, "
                     f"{run['training_wall_s']:.0f} s | {first_text} | {outcome(held['policy'])} | "
                     f"{outcome(held['autopilot'])} | **{held['policy_over_autopilot_arrival']:.2f}** |")
    return "\n".join(lines)


@renderer("nmea-roundtrip")
def nmea_roundtrip_table(data: dict) -> str:
    """docs/nmea.md: tools/nmea_roundtrip.py's table."""
    return _tool("nmea_roundtrip").table(data)


@renderer("nmea-inputs")
def nmea_inputs_table(*data: dict) -> str:
    """docs/nmea.md: tools/nmea_inputs.py's table, the rows of every source together."""
    return _tool("nmea_inputs").table([r for d in data for r in d["rows"]])


@renderer("bench-polar")
def bench_polar_table(data: dict) -> str:
    """docs/scale.md: ``taichi-sail bench --polar``'s table."""
    from taichi_sail.runners.bench_polar import format_markdown

    return format_markdown(data)


@renderer("markdown")
def markdown_file(text: str) -> str:
    """A Markdown table a command writes itself (``tools/acceptance.py --markdown``), as it is."""
    return text


def _read(path: Path):
    """A source: JSON, or the text of a Markdown file."""
    return path.read_text() if path.suffix == ".md" else json.loads(path.read_text())


@renderer("vector-limits")
def vector_limits_table(data: dict) -> str:
    """tools/vector_limits.py: what limits the kernel per backend."""
    return _tool("vector_limits").markdown(data)


@renderer("polar-methods")
def polar_methods_table(data: dict) -> str:
    """tools/polar_methods.py: how far the autopilot's polar by its method moved from the full grid's."""
    return _tool("polar_methods").markdown(data["rows"])


@renderer("cpu-blocks")
def cpu_blocks_table(data: dict) -> str:
    """tools/cpu_blocks.py: how the CPU backend splits a launch's boats between the cores."""
    return _tool("cpu_blocks").markdown(data)


def documents(root: Path = ROOT) -> list[Path]:
    return sorted({p for pattern in DOCUMENTS for p in root.glob(pattern)})


def _missing_body(paths: list[str]) -> str:
    return (f"*Not measured yet: `make docs-results` writes {', '.join(f'`{p}`' for p in paths)}.*\n")


def render(text: str, root: Path = ROOT, missing: list[str] | None = None) -> tuple[str, list[str]]:
    """``text`` with every table block rendered again, and the names of the blocks that changed. The sources
    that do not exist yet are appended to ``missing`` (their block says so)."""
    changed = []

    def replace(match):
        name, sources = match.group("name"), match.group("sources").split()
        if name not in RENDERERS:
            raise SystemExit(f"doc_tables: unknown renderer {name!r} (known: {', '.join(sorted(RENDERERS))})")
        absent = [s for s in sources if not (root / s).exists()]
        if absent:
            if missing is not None:
                missing.extend(absent)
            body = _missing_body(absent)
        else:
            body = RENDERERS[name](*(_read(root / s) for s in sources)).rstrip("\n") + "\n"
        if body != match.group("body"):
            changed.append(f"{name} {' '.join(sources)}")
        return match.group(1) + body + match.group(5)

    return BLOCK.sub(replace, text), changed


def blocks(text: str) -> list[tuple[str, list[str]]]:
    """(renderer, sources) of every table block in ``text``."""
    return [(m.group("name"), m.group("sources").split()) for m in BLOCK.finditer(text)]


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    mode = p.add_mutually_exclusive_group()
    mode.add_argument("--write", action="store_true", help="render every table into its document")
    mode.add_argument("--check", action="store_true", help="exit 1 if a table differs from its JSON (default)")
    mode.add_argument("--list", action="store_true", help="print each table's document, renderer and sources")
    args = p.parse_args(argv)
    stale, missing = [], []
    for path in documents():
        text = path.read_text()
        if args.list:
            for name, sources in blocks(text):
                print(f"{path.relative_to(ROOT)}: {name} {' '.join(sources)}")
            continue
        new, changed = render(text, missing=missing)
        stale += [f"{path.relative_to(ROOT)}: {c}" for c in changed]
        if args.write and new != text:
            path.write_text(new)
    for s in stale:
        print(("rendered " if args.write else "stale table ") + s, file=sys.stderr)
    for m in sorted(set(missing)):
        print(f"not measured yet: {m}", file=sys.stderr)
    return 1 if stale and not args.write else 0


if __name__ == "__main__":
    sys.exit(main())
