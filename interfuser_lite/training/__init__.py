"""The paper's training half: the loss (`losses`), the recipe (`recipe`), the loop (`trainer`)
with its state and data order (`state`, `sampling`, `distributed`, `run_folder`, `fine_tune`),
the validation metrics (`validation`) and the `train`/`validate` commands (`cli`)."""
