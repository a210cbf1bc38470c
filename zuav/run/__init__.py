"""The run directory and its files, written the same way by `zuav sim` and `zuav up`.

- `runlog`: the run directory (run.json, episodes.jsonl, the CSV rows), its status;
- `files`: the one atomic file writer;
- `recording`: the MCAP recording and its segments;
- `checkpoint`, `statefile`, `policies`: an agent's state on disk (checkpoints, the
  trained policies);
- `learning`, `tensorboard`: the learning record (learning.jsonl, TensorBoard scalars);
- `resume`: where `zuav up --resume` goes on, the files cut to there.
"""
