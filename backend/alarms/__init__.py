"""Alarms and their delivery: rules that turn a control step's facts into conditions, the
alarm states (raised, acknowledged, cleared; one per condition) and the outbox that delivers
alarms and settings to webhook and e-mail targets."""
