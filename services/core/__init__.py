"""What every stage shares: the exception tree and 2-D rigid transforms."""
