"""applied_settings.problems: what a gateway reports went wrong at the actuators (a failed
write, a feedback away from its setpoint, no feedback), as structured entries beside the note

Revision ID: 0010
Revises: 0009
"""

import sqlalchemy as sa
from alembic import op

revision = "0010"
down_revision = "0009"
branch_labels = None
depends_on = None


def upgrade() -> None:
    with op.batch_alter_table("applied_settings", schema=None) as batch_op:
        batch_op.add_column(
            sa.Column("problems", sa.JSON(), nullable=False, server_default=sa.text("'[]'"))
        )


def downgrade() -> None:
    with op.batch_alter_table("applied_settings", schema=None) as batch_op:
        batch_op.drop_column("problems")
