"""One episode of the PettingZoo merge env: a random merger against a level-2 ql-k target car."""
import sys

from bridge.env import parallel_env

seed = int(sys.argv[1]) if len(sys.argv) > 1 else 0
env = parallel_env(model="results/paper/stages/learn/models/qlk.json",  # a learned model
                   qlk_levels={"target": 2})  # the target car is its ql-2 driver
observations, infos = env.reset(seed=seed)
env.action_space("merger").seed(seed)
total, steps = 0.0, 0
while env.agents:
    actions = {agent: env.action_space(agent).sample() for agent in env.agents}
    observations, rewards, terminations, truncations, infos = env.step(actions)
    total += rewards["merger"]
    steps += 1
end = "terminated" if terminations["merger"] else "truncated"
print(f"episode: {steps} steps, merger return {total:.4f}, {end} in grid state "
      f"{infos['merger']['state']}, collision {infos['merger']['collision']}")
env.close()
