"""pda_net package."""
