"""Studies: named groups of sweeps whose records make one scored table and one figure, with the
published numbers beside ours.

``benchmark study NAME --backend B`` runs every arm of study ``NAME`` on engine ``B`` (each arm
a sweep: one (task, method, method overrides) × the study's seeds; all arms' cells share one
resumable pool, local or Ray, seed by seed), then writes ``OUT/NAME/table-B.{md,json,csv}`` and
``OUT/NAME/NAME-B.png``. Every study states its budget (env steps per run, seeds) and the run
records its wall time (``OUT/NAME/timing-B.json``). ``--budget-steps`` / ``--seeds`` run a
smaller version (the table says which budget its records had).

A study is data plus hooks (``catalogue``): its arms, budget, seeds, engines and the reference
study's numbers with their source; where it departs from the common steps, a hook. One runner
(``run``: the cells; ``scoring``: their checkpoints on the whole evaluation set) and one
reporter (``report``) serve every study; ``steps`` calls a study's hooks or the common steps,
and the command line only dispatches. The study-specific hooks are in ``analyses``.

The studies of the uncertainty-aware residual RL study (demonstration quality and the
uncertainty terms; issue "Residual PPO"), on the hand tasks:

=============  ==================================================================================
name           arms (residual PPO on a BC prior; ``prior`` overrides of ``residual-ppo``)
=============  ==================================================================================
noise          trigger-lever and test-tube-rack, priors on demonstrations at noise 0.005 / 0.01 /
               0.02 (BC on the executed, noisy actions of 50 episodes)
size           write-on-paper, priors on 10 / 30 / 50 successful episodes drawn uniformly from one
               2,500-episode collection (the collection of root seed 0, shared by every seed)
quality        write-on-paper, the 50 episodes of highest / middle / lowest return vs a random 50
fit            write-on-paper, priors fit for 50 / 100 / 150 / 300 BC epochs on the highest 50
consistency    write-on-paper, priors on subsets of the first 500 successful episodes of the
               collection: the most alike 10 of one k-means cluster (k = 40) of their t-SNE map,
               the best clusters by mean return (k = 200) up to 50, the 10 of highest return,
               and all 500 (``resbench.tasks.demos.consistency``; its analysis hook,
               ``analyses.consistency``, writes the t-SNE figure and each subset's mean return
               and similarity)
uncertainty    write-on-paper: residual-ppo vs uncertainty-loss-ppo vs uncertainty-reward-ppo
=============  ==================================================================================

And the object-centric residual RL study of block insertion (issue "block-insertion study"):
``block-insertion`` (promp and residual SAC always on / distance gate / variance gate, 5 seeds ×
50 training episodes, the seed study's numbers beside ours), and ``transfer``: the two gates
trained on each engine (the block-insertion study's own cells, shared) and scored on the other
with ``benchmark eval``'s machinery, a 2×2 table (train engine × eval engine) per method
(``analyses.transfer``, its run and table hooks). The block-insertion study's table also
reports the final precision (median and 90th percentile of the block's position error in the
hole frame and its lateral / axial parts, ``analyses.precision``); ``gate-sensitivity`` sweeps
the distance gate's radius (1 / 2 / 5 / 10 cm) and the variance gate's ε (1 / 3 / 10 mm) on its
seeds (its defaults' cells shared with it; ``analyses.gate_sensitivity`` draws success vs
threshold).

``robustness``: the trained policies of other studies' runs (block insertion's five methods,
write-on-paper's bc-dart / residual-ppo / uncertainty-loss-ppo; trained through their source
studies' cells where missing) each scored, without retraining, under the versioned perturbation
set of ``perturbations`` (``analyses.robustness``, ``analyses.robustness_table``).

Records of a study live under ``OUT/NAME/`` (one sweep per group of arms that share a task and
overrides, all run in one pool; arms are told apart by method and overrides), so a study
resumes where it stopped and two studies never mix their records; a cell another study under
the same ``OUT`` has already run is shared, not trained again (``run``).
"""

from resbench.studies.analyses.consistency import (consistency_analysis, consistency_markdown,
                                                   plot_consistency)
from resbench.studies.analyses.transfer import run_transfer, transfer_table
from resbench.studies.catalogue import (ALL, DEFAULT_BUDGET_STEPS, DEFAULT_SEEDS, STUDIES,
                                        TRANSFER_METHODS, Arm, Hooks, Published, Source, Study,
                                        get_study, listed)
from resbench.studies.records import arm_records, record_key
from resbench.studies.report import plot_study, study_table, to_markdown, write_outputs
from resbench.studies.run import (run_budget_steps, run_study, share_identical_cells,
                                  study_sweeps, task_episode_steps)
from resbench.studies.scoring import (EVAL_ENV_WORKERS, checkpoint_dir, load_checkpoint_scores,
                                      score_checkpoints)
from resbench.studies.steps import MissingRecords, StudyRequest, run_and_score, write_report

# The three steps themselves (``steps.analyse``, ``steps.run``, ``steps.report``) are called
# through ``steps``: a package-level ``run`` would hide the ``run`` module.
__all__ = [
    "ALL", "DEFAULT_BUDGET_STEPS", "DEFAULT_SEEDS", "EVAL_ENV_WORKERS", "STUDIES", "TRANSFER_METHODS",
    "Arm", "Hooks", "MissingRecords", "Published", "Source", "Study", "StudyRequest",
    "arm_records", "checkpoint_dir", "consistency_analysis", "consistency_markdown", "get_study",
    "listed", "load_checkpoint_scores", "plot_consistency", "plot_study", "record_key",
    "run_and_score", "run_budget_steps", "run_study", "run_transfer", "score_checkpoints",
    "share_identical_cells", "study_sweeps", "study_table", "task_episode_steps", "to_markdown",
    "transfer_table", "write_outputs", "write_report",
]
