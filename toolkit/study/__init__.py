"""What is done with the methods: one run path (``run``), the metrics (``metrics``), the files of a run
(``output``), sweeps (``sweep_config``, ``sweep``), the checks (``checks``) of ``verify`` and
``reproduce``, the figures, the comparison table and the benchmarks."""
