"""The application: the `spl` command and what it runs over whole studies (reproduce, report,
ablate, sensitivity, construction, doctor, export, score). Nothing below it imports it.
"""
