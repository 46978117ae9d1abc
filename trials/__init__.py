"""Orchestration: running controllers against worlds, many times, and judging the runs.

Not the method (that is :mod:`core`) and not a world or a device (that is :mod:`hw`):

- :mod:`trials.episode` — the one episode runner and its one definition of success;
- :mod:`trials.results` — what an episode and a batch report (the trial JSON);
- :mod:`trials.log` — the JSON-lines trial log, written as it goes and read back;
- :mod:`trials.batch` — many seeded episodes in worker processes;
- :mod:`trials.stats` — Wilson intervals and the exact McNemar test for paired runs;
- :mod:`trials.diagnose` — where an episode's time went;
- :mod:`trials.hil` — an episode through the whole hardware chain;
- :mod:`trials.redecide` — a recorded run's decisions made again and checked;
- :mod:`trials.plot` — the one top-view plotter (a decision, a run);
- :mod:`trials.ablation` — each extension of the paper at its paper value, paired.

Dependencies point one way: ``console -> trials -> hw -> core``.
"""
