"""Learning (layer 6): backbones, checkpoints, inference, frozen policies, the policy kinds, PPO training and the
learned controllers."""
