- from_round: 150
  changes:
    eval_cells:
    - - 10
      - 0.3
      - 8
    - - 20
      - 0.3
      - 8
    - - 20
      - 0.3
      - 16
    - - 40
      - 0.1
      - 64
    - - 40
      - 0.1
      - 128
    - - maze
      - 32
      - 16
- from_round: 500
  changes:
    keep_snapshots: true
- from_round: 550
  changes:
    eval_every: 1000
