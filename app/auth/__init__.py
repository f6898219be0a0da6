"""Who may do what: users and their roles, browser sessions, API tokens (see README, "Security")."""
