# MuJoCo Hopper-v5 (gymnasium). `styles` orders the dimensions of every style vector.
defaults:
  - hopper_schema
  - _self_

name: hopper
gym_id: Hopper-v5
styles: [smooth, energy, posture, speed]
num_envs: 1
# Episode limits come from the profile (smoke turns early termination off so 40-step windows exist).
max_episode_steps: ${profile.max_episode_steps}
terminate_when_unhealthy: ${profile.terminate_when_unhealthy}
gym_kwargs: {}
