"""The assurance campaign: thousands of random closed-loop runs, each judged by verdicts.

``spec`` (the campaign spec file), ``envelope`` (the SOE table, the SOE spec's criteria and the
EPS margins the verdicts judge against), ``sample`` (one random scenario per (seed, index)),
``verdict`` (the facts of one run), ``run`` (executors, progress, resume), ``report``
(campaign.json / campaign.md / failures), ``plot``, ``cli`` and ``bench``.
"""
