"""Running agents with shields: the episode loop, training, collection, comparisons,
sweeps and learning-curve figures."""

from shieldkit.evaluation.ca_curve import CALearningCurve, ca_learning_curve
from shieldkit.evaluation.collect import Transitions as Transitions  # deprecated (0.4)
from shieldkit.evaluation.collect import collect, random_transitions
from shieldkit.evaluation.collect import step_unsafe as step_unsafe  # deprecated (0.4)
from shieldkit.evaluation.compare import compare
from shieldkit.evaluation.comparison import BASELINE, WINDOWS, Comparison
from shieldkit.evaluation.dataset import TransitionData, collect_transitions, horizon_labels
from shieldkit.evaluation.episodes import (
    METRICS,
    EpisodeLog,
    EpisodeMetrics,
    EpisodicAgent,
    run_episodes,
    table_rows,
    train_agent,
)
from shieldkit.evaluation.figures import new_figure, plot_curves, save_png, smooth
from shieldkit.evaluation.learner import Learner, RandomLearner, TabularLearner
from shieldkit.evaluation.policies import AgentPolicy, CollectionPolicy, EpsilonGreedy, RandomPolicy
from shieldkit.evaluation.risk_maps import plot_cartpole_risk_map, plot_cliff_risk_map
from shieldkit.evaluation.sweep import grid_points, point_name, sweep
from shieldkit.evaluation.video import EpisodeRecording, record_episode

# Transitions and step_unsafe warn when used (TransitionData and shieldkit.info.is_unsafe
# replace them) and stay out of __all__.
__all__ = ["BASELINE", "METRICS", "WINDOWS", "AgentPolicy", "CALearningCurve",
           "CollectionPolicy", "Comparison", "EpisodeLog", "EpisodeMetrics",
           "EpisodeRecording", "EpisodicAgent", "EpsilonGreedy", "Learner", "RandomLearner",
           "RandomPolicy", "TabularLearner", "TransitionData", "ca_learning_curve", "collect",
           "collect_transitions", "compare", "grid_points", "horizon_labels", "new_figure",
           "plot_cartpole_risk_map", "plot_cliff_risk_map", "plot_curves", "point_name",
           "random_transitions", "record_episode", "run_episodes", "save_png", "smooth",
           "sweep", "table_rows", "train_agent"]
