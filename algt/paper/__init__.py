"""The method's two tables on the real UrbanLaneGraph data, with its own protocol (``algt paper-tables``).

Protocol (the method's): **Palo Alto only**. Every model trains on the Palo Alto train tiles; the
ablation table is scored on the Palo Alto eval (validation) tiles, the comparison table on the
Palo Alto test tiles. The public release withholds the test tiles: without
``<data>/paloalto/tiles/test/`` the test-set row is listed and skipped with that reason.

Rows (``ABLATION_ROWS``, ``TEST_ROWS``) name a config of ``configs/paper/``. Rows whose resolved
configs are equal share one training: "Polyline", "PSPNet" and "(4,4,128,10)" are the ablation
base model (``ablation.yaml``), and the test-set model (``default.yaml``, PSPNet + ResNet-50) is the
"PSPNet + ResNet-50" ablation row's training, so 9 + 1 rows need 7 trainings. Ablation rows are
scored with the final weights (``checkpoint-last.pt``: no selection on the split they are scored
on); the test row with ``checkpoint-best.pt``, chosen on the eval split during training.

Layout under ``out`` (every step resumable, row by row)::

    data/<city>/{train,eval,test}/     prepared samples (``.prepared.json`` once complete)
    runs/<training>/                   algt train output; eval-<split>.json, submission-<split>.pickle
    ablation.md, ablation.json         the ablation table, each row beside the published figures
    test.md, test.json                 the test-set table, likewise

:func:`build_plan` resolves the rows into trainings and evaluations (with their status and the
time they would take at given or measured step rates); :func:`run_plan` does what is left;
:func:`write_tables` writes both tables from what is done.

Modules: ``rows`` (the tables' rows and published figures), ``plan`` (:func:`build_plan`,
:func:`format_plan`), ``speed`` (:func:`measure_step_rates`), ``run`` (:func:`run_plan`),
``tables`` (:func:`write_tables`).
"""

from algt.paper.plan import Evaluation, Plan, Training, build_plan, format_plan, paper_configs_dir
from algt.paper.rows import ABLATION_ROWS, CITY, PUBLISHED_ABLATION_BASE, PUBLISHED_TEST, TEST_ROWS, Row
from algt.paper.run import evaluate_checkpoint, prepare_split, run_plan
from algt.paper.speed import measure_step_rates
from algt.paper.tables import write_tables

__all__ = ["CITY", "Row", "ABLATION_ROWS", "TEST_ROWS", "PUBLISHED_ABLATION_BASE", "PUBLISHED_TEST",
           "Training", "Evaluation", "Plan", "paper_configs_dir", "build_plan", "format_plan", "measure_step_rates",
           "prepare_split", "evaluate_checkpoint", "run_plan", "write_tables"]
