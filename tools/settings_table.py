"""The autopilot's settings as a markdown table (group, name, default, range, unit, meaning), from the field
metadata of ``AutopilotSettings``; angles in rad are also given in degrees.

Usage: .venv/bin/python tools/settings_table.py > table.md
"""

import math

from taichi_sail.control.settings import SETTING_GROUPS, AutopilotSettings


def rows() -> list[str]:
    out = ["| group | setting | default | range | unit | meaning |", "|---|---|---|---|---|---|"]
    described = AutopilotSettings.describe()
    for group in SETTING_GROUPS:
        for r in (d for d in described if d["group"] == group):
            default, low, high = r["default"], r["low"], r["high"]
            if r["unit"] == "rad":
                text = f"{default:.4g} ({math.degrees(default):.0f} deg)"
                span = f"{low:.4g} .. {high:.4g}"
            else:
                text, span = f"{default:g}", f"{low:g} .. {high:g}"
            out.append(f"| {group} | `{r['name']}` | {text} | {span} | {r['unit']} | {r['doc']} |")
    return out


if __name__ == "__main__":
    print("\n".join(rows()))
