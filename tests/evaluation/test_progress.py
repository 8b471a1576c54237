"""Progress bars that keep talking: a step longer than a bar's updates still prints."""

import io
import time

from lrvq.evaluation.progress import TickingBar, agent_bar


def test_a_ticking_bar_redraws_between_updates_and_stops_when_closed():
    out = io.StringIO()
    bar = TickingBar(total=10, desc="slow step", file=out, every=0.05, mininterval=0)
    time.sleep(0.4)  # no update at all: the ticker alone redraws
    drawn = out.getvalue().count("slow step")
    assert drawn >= 4
    bar.close()
    after = out.getvalue().count("slow step")
    time.sleep(0.2)
    assert out.getvalue().count("slow step") == after  # closed: the ticker is gone


def test_a_disabled_bar_prints_nothing_and_starts_no_thread():
    out = io.StringIO()
    bar = agent_bar(5, "quiet", False, file=out)
    assert bar._ticker is None
    bar.update(5)
    bar.close()
    assert out.getvalue() == ""


def test_the_report_passes_show_their_own_bars(capsys):
    """The reconstruction report and the prior's accuracy passes each show a bar (they ran
    silently after the forecasting bar reached 100%, ~40 s on the SDD test split)."""
    from lrvq.evaluation.model_report import diagnostics
    from tests.synthetic import scenes, tiny_lrvq

    model, toy = tiny_lrvq(), scenes(6)
    diagnostics(model, toy, 1.0, toy.num_agents, progress=True)
    err = capsys.readouterr().err
    for desc in ("reconstruction report", "prior accuracy", "prior accuracy, sampled chains"):
        assert desc in err
    diagnostics(model, toy, 1.0, toy.num_agents, progress=False)
    assert capsys.readouterr().err == ""
