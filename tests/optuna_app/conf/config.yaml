defaults:
  - override hydra/sweeper: dbfly_optuna
  - _self_

x: 0.0
n: 4
mode: paper
as_dict: false
fail_trial: -1
bad_trial: -1

hydra:
  sweeper:
    direction: maximize
    seed: 0
    params:
      x: "float(-2.0, 6.0)"
      n: "int(4, 16, step=4)"
      mode: "choice(paper, release)"
