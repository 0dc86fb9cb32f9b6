"""The evaluation job: the closed-loop run over a split (`job`), its directory (`records`: episodes.jsonl,
config, results.json), ALFRED's metrics (`metrics`), its speed (`bench`), the trained model as a policy
(`model_policy`) and the teacher-forced metrics (`teacher_forced`). The world it runs is `alfredmat.sim`."""
