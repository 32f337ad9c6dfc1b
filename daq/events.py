"""The vocabulary of a session: every event kind on /events, in one place.

Each event is recorded by the daemon (or, off-line, by the cohort writer) and read back by
read_session and learners.dataset. The operator's control commands of the same name
(docs/daemon.md) cause the first six; the predictor records the last four.
"""

from __future__ import annotations

EVENT_SESSION_START = "session.start"  # fields: pair, persona, task, subject, notes
EVENT_SESSION_STOP = "session.stop"  # fields: reason (when not asked for)
EVENT_TRIAL_START = "trial.start"  # fields: variation, repetition, bias_applied
EVENT_TRIAL_STOP = "trial.stop"  # fields: reason (when closed by the session's end)
EVENT_MARK = "mark"  # fields: index (task point index, 0-based)
EVENT_BIAS_CAPTURE = "bias.capture"  # fields: variation, seconds, bias ((3, 6) nested list), residual, samples
EVENT_MODEL_LOAD = "model.load"  # fields: learner, path, variations, command_frames, conditioned_on
EVENT_MODEL_UNLOAD = "model.unload"  # fields: unloaded
EVENT_PREDICTION_DISABLED = "prediction.disabled"  # fields: cause, reason (a safety stop)
EVENT_PREDICTION_ENABLED = "prediction.enabled"  # fields: after (the safety stop it ends)
EVENT_STREAM_RESTART = "stream.restart"  # fields: device, cause (restart | source), message_type, from/to counter
EVENT_STREAM_REFUSED = "stream.refused"  # fields: device, seconds, refused (reason -> count): all data refused
EVENT_THREAD_DIED = "thread.died"  # fields: thread, error (the daemon exits non-zero at the end)
