"""Security of a deployment: certificates, mutual TLS configuration of Zenoh sessions, access control."""
