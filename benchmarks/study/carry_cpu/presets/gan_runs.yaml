runs:
