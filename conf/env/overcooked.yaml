# Overcooked (PettingZoo over the `overcooked` package, paper §4.1): two chefs, player 0 is the one
# styleshot fine-tunes. `styles` orders the dimensions of every style vector (App. B / C.1).
defaults:
  - /schema/env/overcooked@_here_
  - _self_

name: overcooked
layout: cramped_room        # any layout the package ships (styleshot.envs.overcooked.layouts())
horizon: 400                # steps per episode (the episode truncates there)
styles: [selfish, cooperative, enjoyable, efficient]
observation: flat           # each player's lossless encoding (W x H x 26), flattened; or grid
shaping_factor: 1.0         # team reward = deliveries (20 each) + this x the package's shaped rewards
# Games per TorchRL env, stepped in lockstep (out of phase), for the team's training: the profile's
# (250 at quick and paper; 8 at smoke). 250 keeps 0.79-0.84 of the raw game's speed (`styleshot.bench
# overcooked_env`; one game: 0.22) and trains the quick team about 3x faster; Table 1 depends on the team's
# seed at either count (experiments/RESULTS.md). A fine-tune steps finetune.num_envs games (1); evaluations
# and dataset rollouts play one at a time.
num_envs: ${oc.select:profile.budget.overcooked_ppo.num_envs,1}
