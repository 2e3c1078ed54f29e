"""Experiments (layer 7): trials, scoring, batched execution, Table 1 and Figure 1."""

from ._experiments import ESCAPE_EDGES as ESCAPE_EDGES
from ._experiments import PAPER_TABLE1 as PAPER_TABLE1
from ._experiments import PlantRecord as PlantRecord
from ._experiments import Table1Row as Table1Row
from ._experiments import Trial as Trial
from ._experiments import TrialConfig as TrialConfig
from ._experiments import TrialOutcome as TrialOutcome
from ._experiments import TrialResult as TrialResult
from ._experiments import figure1_trial as figure1_trial
from ._experiments import gho_trial as gho_trial
from ._experiments import make_trials as make_trials
from ._experiments import plant_record as plant_record
from ._experiments import row_summary as row_summary
from ._experiments import run_trials as run_trials
from ._experiments import table1 as table1
from ._experiments import table1_config as table1_config
from ._experiments import table1_system as table1_system
from ._experiments import table1_trials as table1_trials
from ._experiments import trial_result as trial_result
from ._newton_trial import NewtonDetails as NewtonDetails
from ._newton_trial import newton_trial as newton_trial
from ._newton_trial import newton_trial_details as newton_trial_details
