"""Experiments (layer 7): trials, scoring, batched execution, Table 1 and Figure 1."""

from ._batch import run_trials as run_trials
from ._figure1 import figure1_trial as figure1_trial
from ._newton_trial import newton_trial as newton_trial
from ._newton_trial import newton_trial_details as newton_trial_details
from ._plant import plant_record as plant_record
from ._scoring import row_summary as row_summary
from ._scoring import trial_result as trial_result
from ._table1 import PAPER_TABLE1 as PAPER_TABLE1
from ._table1 import TABLE1_ESTIMATORS as TABLE1_ESTIMATORS
from ._table1 import Table1Row as Table1Row
from ._table1 import table1 as table1
from ._table1 import table1_config as table1_config
from ._table1 import table1_system as table1_system
from ._table1 import table1_trials as table1_trials
from ._trial import estimator_trial as estimator_trial
from ._trial import gho_trial as gho_trial
from ._trials import PlantOutcome as PlantOutcome
from ._trials import PlantRecord as PlantRecord
from ._trials import Trial as Trial
from ._trials import TrialConfig as TrialConfig
from ._trials import TrialOutcome as TrialOutcome
from ._trials import TrialResult as TrialResult
from ._trials import make_trials as make_trials
