"""Trade studies: design of experiments and global sensitivity over the simulator's parameters.

Pure machinery (no service imports): :mod:`.spec` (factors, designs, responses), :mod:`.design`
(full factorial, Latin hypercube, Sobol'/Saltelli, Morris, Monte Carlo, explicit list), :mod:`.optimize`
(Optuna ask/tell optimisation with noise-aware Pareto fronts),
:mod:`.analysis` (table, Sobol' S1/ST with bootstrap intervals and Morris via SALib, main
effects), :mod:`.plots` (PNG) and :mod:`.runner` (pluggable models, the synchronous driver).
The viewpoint service (``service.studies``) fans the same cases out through its run queue.
"""

from .analysis import CaseOutcome, ResponseError, analyze, extract, extract_responses, table_csv, table_rows
from .design import DesignMatrix, build_design, case_parameters, n_cases
from .optimize import Candidate, Optimizer, cost_bound, max_evaluations, run_optimization
from .plots import OPTIMIZE_PLOT_FILES, PLOT_FILES, plot_files, write_plots
from .runner import FunctionModel, LocalSimulationModel, Model, evaluate_case, run_study, write_outputs
from .spec import DESIGNS, MAX_CASES, Factor, StudyError, StudySpec, parse_spec

__all__ = ["CaseOutcome", "ResponseError", "analyze", "extract", "extract_responses", "table_csv", "table_rows",
           "DesignMatrix", "build_design", "case_parameters", "n_cases", "PLOT_FILES", "write_plots",
           "OPTIMIZE_PLOT_FILES", "plot_files", "Candidate", "Optimizer", "cost_bound", "max_evaluations",
           "run_optimization",
           "FunctionModel", "LocalSimulationModel", "Model", "evaluate_case", "run_study", "write_outputs",
           "DESIGNS", "MAX_CASES", "Factor", "StudyError", "StudySpec", "parse_spec"]
