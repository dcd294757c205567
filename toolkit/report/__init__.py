"""Section IV reproduced: figures, the report, and the verification of learned against optimal gains."""
