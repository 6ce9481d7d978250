- from_round: 1150
  changes:
    imitation_warmup_rounds: 1200
