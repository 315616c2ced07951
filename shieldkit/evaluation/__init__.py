"""Running agents with shields: the episode loop, training, collection, comparisons,
sweeps and learning-curve figures."""

from shieldkit.evaluation.ca_curve import CALearningCurve, ca_learning_curve
from shieldkit.evaluation.collect import Transitions, collect, random_transitions, step_unsafe
from shieldkit.evaluation.compare import compare
from shieldkit.evaluation.comparison import BASELINE, WINDOWS, Comparison
from shieldkit.evaluation.dataset import TransitionData, collect_transitions, horizon_labels
from shieldkit.evaluation.episodes import (
    METRICS,
    EpisodeLog,
    EpisodicAgent,
    run_episodes,
    table_rows,
    train_agent,
)
from shieldkit.evaluation.figures import new_figure, plot_curves, save_png, smooth
from shieldkit.evaluation.learner import Learner, RandomLearner, TabularLearner
from shieldkit.evaluation.policies import CollectionPolicy, EpsilonGreedy, RandomPolicy
from shieldkit.evaluation.risk_maps import plot_cartpole_risk_map, plot_cliff_risk_map
from shieldkit.evaluation.sweep import grid_points, point_name, sweep
from shieldkit.evaluation.video import EpisodeRecording, record_episode

__all__ = ["BASELINE", "METRICS", "WINDOWS", "CALearningCurve", "CollectionPolicy", "Comparison",
           "EpisodeLog", "EpisodeRecording", "EpisodicAgent", "EpsilonGreedy", "Learner",
           "RandomLearner", "RandomPolicy", "TabularLearner", "TransitionData", "Transitions",
           "ca_learning_curve", "collect", "collect_transitions", "compare", "grid_points",
           "horizon_labels", "new_figure", "plot_cartpole_risk_map", "plot_cliff_risk_map",
           "plot_curves", "point_name", "random_transitions", "record_episode", "run_episodes",
           "save_png", "smooth", "step_unsafe", "sweep", "table_rows", "train_agent"]
