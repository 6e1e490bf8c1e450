"""Learned assistants: expert data and its format (:mod:`.dataset`), the imitation MLP
(:mod:`.mlp`), behaviour cloning and DAgger (:mod:`.dagger`, all of it in one import:
:mod:`.imitation`), experts for labelling (:mod:`.experts`), closed-loop evaluation
(:mod:`.evaluation`), observation features (:mod:`.obs_features`, the goal predictor's
belief as entries: :mod:`.intent_obs`), the stable-baselines3 wrappers and the residual
agent (:mod:`.residual`, its goal features :mod:`.intent_features`), and the loading of
saved checkpoints (:mod:`.learned`, :mod:`.file_format`; the shipped ones are in
``policies/checkpoints/``)."""
