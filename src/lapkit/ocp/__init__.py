"""Transcription pieces shared by the reference OCP and the online NMPC."""
