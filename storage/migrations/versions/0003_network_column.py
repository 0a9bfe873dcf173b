"""forecasts, runs (closed loops, plans, sweep members) and sweeps carry their network

Revision ID: 0003
Revises: 0002

Every row made before this revision belongs to Astlingen, the only network the service served.
"""

import sqlalchemy as sa
from alembic import op

revision = "0003"
down_revision = "0002"
branch_labels = None
depends_on = None

TABLES = ("forecasts", "runs", "sweeps")


def upgrade() -> None:
    for table in TABLES:
        with op.batch_alter_table(table, schema=None) as batch_op:
            batch_op.add_column(
                sa.Column(
                    "network", sa.String(length=255), nullable=False, server_default="astlingen"
                )
            )
            batch_op.create_index(f"ix_{table}_network", ["network"], unique=False)


def downgrade() -> None:
    for table in reversed(TABLES):
        with op.batch_alter_table(table, schema=None) as batch_op:
            batch_op.drop_index(f"ix_{table}_network")
            batch_op.drop_column("network")
