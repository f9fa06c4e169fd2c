"""The launch profiles of a deployment on three hosts, installed as package data
(the access control is generated from their service lists)."""
