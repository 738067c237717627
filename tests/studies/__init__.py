"""The long studies: the flip study (:mod:`studies.flipstudy`), the app's soak and its
memory after a big upload (:mod:`studies.soak`). They are the test harness's, not the
product's; ``python tests/studies/run.py`` runs them (README, Tests)."""
