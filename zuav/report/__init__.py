"""`zuav report`: the paper's figures and a table, from one or more run directories.

Figures (PNG, `DPI` dots per inch, sizes below):

    cdr_episodes.png       CDR against the episode, one line per run      CURVE_SIZE
    ee_episodes.png        total EE (bits/J) against the episode          CURVE_SIZE
    energy_episodes.png    total energy (kJ) against the episode          CURVE_SIZE
    after_training.png     CDR (mean over the steps, and the last step's),
                           EE normalised to DACEMAD-DDQN's mean, and
                           energy per approach, bars over seeds           AFTER_SIZE
    trajectories-<i>-<approach>-<scenario>-s<seed>.png
                           each run's UAV paths over the users at the
                           episodes shown, 3-D (x, y, h) and top view     trajectory_size(n)

and ``report.md``: the after-training numbers per approach and scenario, in three tables
of at most nine columns (the runs; the CDRs; EE and energy) (mean ± std over
the seeds, i.e. over the runs of that approach and scenario), each approach's difference
to DACEMAD-DDQN in percent next to the paper's claims, and the numbers of every run.

Runs are labelled "approach / scenario / seed N" from their config.toml. Curves show the
raw per-episode values faintly and a trailing moving average over them (under 6 episodes:
only the values, as dots on a line; the title says which). The bars of after_training.png
carry error bars and a dot per run only when some approach has several runs. Episodes are
counted from 1 in figures and in ``--episodes-shown`` (the paper's "10th" and "250th"
episodes), i.e. episodes.jsonl's ``episode`` + 1.

"After training" is, for each run (``--after auto``): its ``eval/`` run directory's
episodes when there is one (`zuav eval`, greedy), the whole run when the run itself is
greedy (run.learn = false, e.g. an eval directory given directly), else the last 10 % of
its training episodes (at least one). ``--after eval`` requires the eval/ directory;
``--after A-B`` takes training episodes A to B (counted from 1), as the authors' box
plots over episodes 200-250 do. Figure titles and the table say which.

Per run, a metric after training is the mean over those episodes of the episode's value
(episodes.jsonl: ``cdr``, ``cdr_last``, ``ee_bits_per_joule``, ``energy_j``; a run
written before ``cdr_last`` existed shows n/a for it). Differences are of the group
means, within one scenario, two ways: relative, (approach - DACEMAD-DDQN) / DACEMAD-DDQN
x 100 % (the paper's "DACEMAD-DDQN beats CMAD-DDQN in CDR by about 21 %" reads as -21 %),
and for the CDRs also absolute, (approach - DACEMAD-DDQN) x 100 in points of CDR, which
is how the authors computed their 21 / 33 / 18 % (AUTHORS-CODE.md).

Users under the trajectories: static layouts are regenerated from config.toml
(`zuav.scenarios.build_user_source`); for SUMO scenarios they are the users of a few
ticks of that episode in recording.mcap (`zuav up`); without a recording none are drawn.

"""

from __future__ import annotations

from zuav.report.figures import (  # noqa: F401
    _WORLD_HEAD,
    CURVES,
    LINESTYLES,
    _colours,
    _figure,
    _save,
    after_figure,
    after_title,
    curve_figure,
    curve_title,
    identical_to,
    parse_shown,
    read_trajectories,
    smooth,
    smoothing_window,
    trajectory_figure,
    users_for,
    users_from_recording,
)
from zuav.report.markdown import Report, make_report, markdown  # noqa: F401
from zuav.report.runs import (  # noqa: F401
    AFTER_SHARE,
    AFTER_SIZE,
    CURVE_SIZE,
    DPI,
    METRICS,
    PAPER_CLAIMS,
    REFERENCE,
    SOURCE_TEXT,
    TRAJECTORY_PANEL,
    Group,
    Run,
    _episodes,
    _order_key,
    approach_name,
    groups_of,
    load_run,
    load_runs,
    parse_after,
    percent_vs,
    points_vs,
    reference,
    trajectory_size,
)
