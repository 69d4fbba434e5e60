"""The residual tracer on blind effects (issue 20): per case, right channel, right mechanism and
added rates over held-out seeds, false additions and unexplained misfits on clean passes of a real
unit, and the tracer's time per pass.
Run:  python benchmarks/bench_tracer.py [--spec benchmarks/campaign_tracer.toml] [--workers 2] [-o OUT]
"""

from __future__ import annotations

from pathlib import Path

import campaign_cli  # benchmarks/campaign_cli.py

HERE = Path(__file__).resolve().parent


def main() -> None:
    args = campaign_cli.parser(__doc__, HERE / "campaign_tracer.toml").parse_args()
    r, out = campaign_cli.run(args, "streamest-trace-")
    print(f"{'case':<34} {'seeds':>5} {'channel':>8} {'mechanism':>9} {'added':>6} {'wrong term':>10} "
          f"{'added elsewhere':>15} {'unexplained':>11} {'s/task':>7}")
    for name, g in r["aggregate"]["groups"].items():
        ch = [v for k, v in g.items() if k.startswith("right_channel.")]
        me = [v for k, v in g.items() if k.startswith("right_mechanism.")]
        ad = [v for k, v in g.items() if k.startswith("added.")]
        wr = [v for k, v in g.items() if k.startswith("wrong_term_added.")]
        fmt = lambda v: f"{100 * v[0]:.0f} %" if v else "-"  # noqa: E731
        print(f"{name:<34} {g['seeds']:>5} {fmt(ch):>8} {fmt(me):>9} {fmt(ad):>6} {fmt(wr):>10} "
              f"{100 * g['added_elsewhere']:>14.0f} % {100 * g['unexplained']:>10.0f} % {g['tracer_seconds']:>7.1f}")
    print(campaign_cli.footer(r, args, out))


if __name__ == "__main__":
    main()
