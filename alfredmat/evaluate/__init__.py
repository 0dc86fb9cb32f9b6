"""Evaluating a trained controller: the closed-loop model policy and teacher-forced metrics."""
