- from_round: 1700
  changes:
    imitation_warmup_rounds: 2000
